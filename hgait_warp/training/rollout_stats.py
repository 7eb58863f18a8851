"""The rollout's logged sums (reward, cost terms, tracking, gait shares, ended episodes, falls): one Warp
kernel per low-level step adds each world's numbers to its own row, and one reduction at the rollout's
end sums the rows. It replaces about 35 small torch ops a step, which a CUDA graph still replays one by
one; per-world rows, not atomics, keep the sums the same from run to run."""

from __future__ import annotations

import torch
import warp as wp

from hgait_warp.gait.constants import NUM_TERMS

# Columns of a world's row: the scalar sums, then the cost terms, then the steps spent in each gait.
REWARD, TRACK, ENDED, ENDED_RETURN, ENDED_LENGTH, FALLS = range(6)
TERMS = 6


@wp.kernel(enable_backward=False)
def accumulate_step(
    # Data in:
    reward_in: wp.array(dtype=wp.float32),
    terms_in: wp.array2d(dtype=wp.float32),
    lin_vel_in: wp.array2d(dtype=wp.float32),
    command_in: wp.array(dtype=wp.float32),
    gait_in: wp.array(dtype=wp.int32),
    done_in: wp.array(dtype=wp.int32),
    timeout_in: wp.array(dtype=wp.int32),
    # Data out:
    ep_return_out: wp.array(dtype=wp.float32),
    ep_length_out: wp.array(dtype=wp.float32),
    sums_out: wp.array2d(dtype=wp.float32),
):
    i = wp.tid()
    r = reward_in[i]
    sums_out[i, REWARD] += r
    sums_out[i, TRACK] += wp.abs(lin_vel_in[i, 0] - command_in[i])
    for m in range(NUM_TERMS):
        sums_out[i, TERMS + m] += terms_in[i, m]
    sums_out[i, TERMS + NUM_TERMS + gait_in[i]] += 1.0
    ret = ep_return_out[i] + r
    length = ep_length_out[i] + 1.0
    if done_in[i] != 0:
        sums_out[i, ENDED] += 1.0
        sums_out[i, ENDED_RETURN] += ret
        sums_out[i, ENDED_LENGTH] += length
        if timeout_in[i] == 0:
            sums_out[i, FALLS] += 1.0
        ret = 0.0
        length = 0.0
    ep_return_out[i] = ret
    ep_length_out[i] = length


class RolloutStats:
    """Per-world sums over one rollout; ``ep_return`` / ``ep_length`` carry the running episodes across
    rollouts (they are checkpointed)."""

    def __init__(self, num_envs: int, num_gaits: int, device: str):
        wp.init()
        self.num_envs, self.device = num_envs, device
        self.ep_return = torch.zeros(num_envs, device=device)
        self.ep_length = torch.zeros(num_envs, device=device)
        self.sums = torch.zeros(num_envs, TERMS + NUM_TERMS + num_gaits, device=device)
        self._wp = [wp.from_torch(t) for t in (self.ep_return, self.ep_length, self.sums)]

    def start(self) -> None:
        self.sums.zero_()

    def add_step(self, env_buf, lin_vel: wp.array) -> None:
        """The step just taken, from the env's Warp buffers (``GaitEnv.buf``)."""
        b = env_buf
        wp.launch(
            accumulate_step,
            dim=self.num_envs,
            inputs=[b.reward, b.terms, lin_vel, b.command, b.gait, b.done, b.timeout],
            outputs=self._wp,
            device=self.device,
        )

    def totals(self) -> dict[str, torch.Tensor]:
        """The runner's logged sums (device tensors): per-step means summed over the steps, counts summed."""
        total = self.sums.sum(0)
        n = self.num_envs
        return {
            "reward": total[REWARD] / n,
            "terms": total[TERMS : TERMS + NUM_TERMS] / n,
            "track": total[TRACK] / n,
            "gait": total[TERMS + NUM_TERMS :],
            "ended": total[ENDED],
            "ended_return": total[ENDED_RETURN],
            "ended_length": total[ENDED_LENGTH],
            "falls": total[FALLS] / n,
        }
