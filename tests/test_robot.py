"""The Laikago MJCF (hgait_warp.sim.robot) against laikago.md, in plain MuJoCo (no Warp)."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from gaitspec.models import LEGS, GaitSpec, JointTriple, Robot
from hgait_warp.sim import robot as R

TOTAL_MASS = 25.433  # laikago.md: 13.733 + 4 * (1.096 + 1.528 + 0.241 + 0.06)


@pytest.fixture(scope="module", params=[8, 12], ids=["8dof", "12dof"])
def model(request) -> tuple[Robot, mujoco.MjModel]:
    robot = Robot(dof=request.param)
    return robot, R.laikago_model(robot)


def hold_pose(robot: Robot, mjm: mujoco.MjModel, kp: float, kd: float, seconds: float) -> dict:
    """Joint PD on the nominal pose (the project's law, at the physics rate) from qpos0."""
    d = mujoco.MjData(mjm)
    qa, va = R.joint_qpos_adr(mjm, robot), R.joint_dof_adr(mjm, robot)
    q0, lim = R.nominal_joint_pos(robot), R.torque_limits(robot)
    fall = set(R.fall_geom_ids(mjm).tolist())
    fell_at = None
    for _ in range(round(seconds / mjm.opt.timestep)):
        d.ctrl[:] = np.clip(kp * (q0 - d.qpos[qa]) - kd * d.qvel[va], -lim, lim)
        mujoco.mj_step(mjm, d)
        touching = {g for c in d.contact[: d.ncon] for g in (c.geom1, c.geom2)}
        if fell_at is None and touching & fall:
            fell_at = d.time
    mujoco.mj_kinematics(mjm, d)
    return {"height": float(d.qpos[2]), "fell_at": fell_at, "feet_z": d.geom_xpos[R.foot_geom_ids(mjm), 2].copy()}


def test_mjcf_is_radian_primitive_only(model):
    robot, _ = model
    xml = R.laikago_mjcf(robot)
    assert '<compiler angle="radian"' in xml
    assert "mesh" not in xml
    mjm = mujoco.MjModel.from_xml_string(xml)
    primitive = {
        mujoco.mjtGeom.mjGEOM_PLANE,
        mujoco.mjtGeom.mjGEOM_BOX,
        mujoco.mjtGeom.mjGEOM_SPHERE,
        mujoco.mjtGeom.mjGEOM_CAPSULE,
    }
    assert set(mjm.geom_type.tolist()) <= {int(t) for t in primitive}


def test_total_mass(model):
    _, mjm = model
    assert float(mjm.body_mass.sum()) == pytest.approx(TOTAL_MASS, rel=0.02)
    assert mjm.body("trunk").mass[0] == pytest.approx(13.733)


def test_joint_order_ranges_and_actuators(model):
    robot, mjm = model
    kinds = ("hip", "thigh", "calf") if robot.dof == 12 else ("thigh", "calf")
    names = [f"{leg}_{k}_joint" for leg in LEGS for k in kinds]
    assert R.joint_names(robot) == names
    assert mjm.nu == len(names) == robot.dof
    assert mjm.njnt == len(names) + 1  # + the free joint
    assert (mujoco.mj_name2id(mjm, mujoco.mjtObj.mjOBJ_JOINT, "FR_hip_joint") >= 0) == (robot.dof == 12)
    # qpos/qvel addresses follow the joint order right after the free joint
    assert R.joint_qpos_adr(mjm, robot).tolist() == list(range(7, 7 + robot.dof))
    assert R.joint_dof_adr(mjm, robot).tolist() == list(range(6, 6 + robot.dof))
    expected_range = {"thigh": (-0.524, 3.927), "calf": (-2.775, -0.611)}
    for jid, name in zip(R.joint_ids(mjm, robot), names):
        leg, kind = name.split("_")[:2]
        lo, hi = mjm.jnt_range[jid]
        assert mjm.jnt_limited[jid]
        if kind == "hip":
            want = (-1.047, 0.873) if leg in ("FR", "RR") else (-0.873, 1.047)
        else:
            want = expected_range[kind]
        assert (lo, hi) == pytest.approx(want)  # radians: a degree range would be 57x wider
        axis = (1, 0, 0) if kind == "hip" else (0, 1, 0)
        assert mjm.jnt_axis[jid].tolist() == list(axis)
    for aid, name in zip(R.actuator_ids(mjm, robot), names):
        kind = name.split("_")[1]
        lim = getattr(robot.torque_limit, kind)
        assert mjm.actuator_trnid[aid, 0] == mujoco.mj_name2id(mjm, mujoco.mjtObj.mjOBJ_JOINT, name)
        assert mjm.actuator_gear[aid, 0] == 1.0
        assert mjm.actuator_ctrlrange[aid].tolist() == [-lim, lim]
        assert mjm.actuator_gaintype[aid] == mujoco.mjtGain.mjGAIN_FIXED
        assert mjm.actuator_biastype[aid] == mujoco.mjtBias.mjBIAS_NONE  # a plain motor: the PD is ours
    assert R.actuator_ids(mjm, robot).tolist() == list(range(robot.dof))


def test_leg_lengths_and_straight_leg_at_zero(model):
    robot, mjm = model
    for leg in LEGS:
        assert np.linalg.norm(mjm.body(f"{leg}_calf").pos) == pytest.approx(0.25)  # thigh joint -> calf joint
        assert np.linalg.norm(mjm.geom(f"{leg}_foot").pos) == pytest.approx(0.25)  # calf joint -> foot centre
        assert mjm.geom(f"{leg}_foot").size[0] == pytest.approx(0.0265)
    # q = 0 is the straight leg of laikago.md: foot centre 0.5 m below the hip, right under it
    d = mujoco.MjData(mjm)
    d.qpos[R.joint_qpos_adr(mjm, robot)] = 0.0
    mujoco.mj_kinematics(mjm, d)
    for leg, gid in zip(LEGS, R.foot_geom_ids(mjm)):
        hip = d.xpos[mjm.body(f"{leg}_hip").id]
        foot = d.geom_xpos[gid]
        assert foot[2] == pytest.approx(hip[2] - 0.5, abs=1e-9)
        assert foot[0] == pytest.approx(hip[0], abs=1e-9)
        side = -1 if leg in ("FR", "RR") else 1
        assert foot[1] - hip[1] == pytest.approx(side * 0.037, abs=1e-9)


def test_qpos0_is_the_nominal_pose_on_the_ground(model):
    robot, mjm = model
    expected = [0, 0, robot.base_height, 1, 0, 0, 0, *R.nominal_joint_pos(robot)]
    assert mjm.qpos0.tolist() == pytest.approx(expected)
    assert mjm.opt.timestep == GaitSpec.model_fields["timing"].default.sim_dt
    d = mujoco.MjData(mjm)
    mujoco.mj_forward(mjm, d)
    feet_z = d.geom_xpos[R.foot_geom_ids(mjm), 2]
    # 0.46 - 0.5 cos 0.5 = 0.0212: the feet start 5 mm into the floor (laikago.md's 0.465 check)
    assert feet_z == pytest.approx(R.nominal_foot_height(robot), abs=1e-9)
    assert np.abs(feet_z - R.FOOT_RADIUS).max() < 0.006
    # only the four feet touch at the nominal pose
    touching = {g for c in d.contact[: d.ncon] for g in (c.geom1, c.geom2)} - {R.floor_geom_id(mjm)}
    assert touching == set(R.foot_geom_ids(mjm).tolist())


def test_only_robot_floor_contacts(model):
    _, mjm = model
    floor = R.floor_geom_id(mjm)
    robot_geoms = [g for g in range(mjm.ngeom) if g != floor]
    for a in robot_geoms:
        assert mjm.geom_contype[a] & mjm.geom_conaffinity[floor] or mjm.geom_conaffinity[a] & mjm.geom_contype[floor]
        for b in robot_geoms:
            assert not (mjm.geom_contype[a] & mjm.geom_conaffinity[b]), (mjm.geom(a).name, mjm.geom(b).name)
    # dropped on its side with limp joints, legs tangled: every contact still involves the floor
    d = mujoco.MjData(mjm)
    d.qpos[3:7] = (math.cos(math.pi / 4), math.sin(math.pi / 4), 0, 0)
    for _ in range(600):
        mujoco.mj_step(mjm, d)
        assert all(floor in (c.geom1, c.geom2) for c in d.contact[: d.ncon])
    touching = {g for c in d.contact[: d.ncon] for g in (c.geom1, c.geom2)}
    assert touching & set(R.fall_geom_ids(mjm).tolist())


def test_fall_and_foot_geoms(model):
    _, mjm = model
    names = {mjm.geom(g).name for g in R.fall_geom_ids(mjm)}
    assert names == {"trunk"} | {f"{leg}_{p}" for leg in LEGS for p in ("hip", "thigh")}
    assert [mjm.geom(g).name for g in R.foot_geom_ids(mjm)] == [f"{leg}_foot" for leg in LEGS]
    assert [mjm.body(b).name for b in R.foot_body_ids(mjm)] == [f"{leg}_calf" for leg in LEGS]


def test_locked_hips_weld_at_the_nominal_angle():
    robot = Robot(dof=8, nominal=JointTriple(hip=0.1, thigh=0.5, calf=-1.0))
    mjm = R.laikago_model(robot)
    d = mujoco.MjData(mjm)
    mujoco.mj_kinematics(mjm, d)
    hip = mjm.body("FR_hip").id
    assert mjm.body_dofnum[hip] == 0
    expected = [math.cos(0.05), math.sin(0.05), 0, 0]  # rotation of 0.1 rad about x
    assert d.xquat[hip].tolist() == pytest.approx(expected)
    feet_z = d.geom_xpos[R.foot_geom_ids(mjm), 2]
    np.testing.assert_allclose(feet_z, R.nominal_foot_height(robot), atol=1e-9)
    assert feet_z[0] < feet_z[1]  # a positive hip angle swings every leg towards +y: right feet go down


def test_stands_under_the_specs_pd(model):
    """The nominal pose holds under the spec's default joint PD: feet on the ground, trunk up, no
    fall contact after 2 s."""
    robot, mjm = model
    r = hold_pose(robot, mjm, kp=robot.kp, kd=robot.kd, seconds=2.0)
    assert r["fell_at"] is None
    assert r["height"] > 0.44
    assert np.abs(r["feet_z"] - R.FOOT_RADIUS).max() < 0.002


def test_the_papers_gains_cannot_hold_the_pose(model):
    """Why the default PD is stiffer than the paper's code: with Kp 40 / Kd 1 our Laikago sags to
    0.43 m in 0.2 s, sits back and rolls over (a thigh touches at about 1.7 s)."""
    robot, mjm = model
    r = hold_pose(robot, mjm, kp=40.0, kd=1.0, seconds=2.0)
    assert r["fell_at"] is not None and r["fell_at"] < 2.0
