"""Buffer sizes of MuJoCo Warp's contact pool and constraint rows for the Laikago model, small as works."""

from __future__ import annotations

import math

import mujoco

from hgait_warp.sim import robot as laikago
from hgait_warp.sim.state_kernels import NUM_FEET

# Contacts a world can have at most (primitive pairs with the plane): sphere 1, capsule 2, box 4 (MuJoCo
# Warp tests all 8 corners, but only one face's 4 can be under the floor unless the trunk sinks through it).
_MAX_CONTACTS_PER_GEOM = {
    int(mujoco.mjtGeom.mjGEOM_BOX): 4,
    int(mujoco.mjtGeom.mjGEOM_SPHERE): 1,
    int(mujoco.mjtGeom.mjGEOM_CAPSULE): 2,
}


def max_contacts_per_world(mjm: mujoco.MjModel) -> int:
    """Upper bound on one world's contacts: every robot geom on the floor at once."""
    floor = laikago.floor_geom_id(mjm)
    return sum(_MAX_CONTACTS_PER_GEOM[int(t)] for g, t in enumerate(mjm.geom_type) if g != floor)


def rows_per_contact(mjm: mujoco.MjModel) -> int:
    condim = int(mjm.geom_condim.max())
    return max(1, 2 * (condim - 1)) if mjm.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL else condim


def standing_rows(mjm: mujoco.MjModel) -> int:
    """Constraint rows of the robot standing: its four foot contacts. A world that cannot hold these
    cannot walk at all, which no reset mends (check_overflow stops then)."""
    return NUM_FEET * rows_per_contact(mjm)


def default_sizes(mjm: mujoco.MjModel) -> tuple[int, int]:
    """(nconmax, njmax) for this model, small as works.

    nconmax is per world but pooled over all worlds (MuJoCo Warp allocates nworld * nconmax): a
    standing robot has 4 foot contacts (and 4 broadphase candidates), a world whose trunk touched is
    reset after that control step, so 16 on average is ample. njmax is a
    strict per-world limit, so it covers the worst single world: every geom on the floor (a robot
    lying down until its reset), each contact with its friction-cone rows, plus one limit row per
    joint; rounded to MuJoCo Warp's tile of 16 rows."""
    nconmax = 16
    rows = max_contacts_per_world(mjm) * rows_per_contact(mjm) + (mjm.njnt - 1)
    njmax = 16 * math.ceil(rows / 16)
    return nconmax, njmax
