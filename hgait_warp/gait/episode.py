"""Episode bookkeeping after each low-level step: step counter, terminations and timeouts, the
high level's reward summed over its sub-steps, and the mask that keeps diverged worlds' samples out
of the PPO batch."""

from __future__ import annotations

import warp as wp

from hgait_warp.gait.constants import NUM_TERMS, GaitConstants


def make_advance_episode(k: GaitConstants):
    episode_steps, na = k.episode_steps, k.num_actions

    @wp.kernel(enable_backward=False, module="unique")
    def advance_episode(
        action: wp.array2d(dtype=wp.float32),
        fell: wp.array(dtype=wp.int32),
        diverged: wp.array(dtype=wp.int32),
        step: wp.array(dtype=wp.int32),
        prev_action: wp.array2d(dtype=wp.float32),
        terms: wp.array2d(dtype=wp.float32),
        reward: wp.array(dtype=wp.float32),
        done: wp.array(dtype=wp.int32),
        timeout: wp.array(dtype=wp.int32),
        valid: wp.array(dtype=wp.int32),
        high_reward: wp.array(dtype=wp.float32),
        high_alive: wp.array(dtype=wp.int32),
        high_done: wp.array(dtype=wp.int32),
        high_timeout: wp.array(dtype=wp.int32),
        diverged_count: wp.array(dtype=wp.int32),
    ):
        i = wp.tid()
        bad = diverged[i] != 0 or not wp.isfinite(reward[i])
        if bad:
            # A diverged world's numbers are garbage: zero them so no NaN reaches torch.
            reward[i] = 0.0
            for m in range(NUM_TERMS):
                terms[i, m] = 0.0
            wp.atomic_add(diverged_count, 0, 1)
        steps = step[i] + 1
        step[i] = steps
        fail = bad or fell[i] != 0
        out_of_time = steps >= episode_steps and not fail
        done[i] = wp.where(fail or out_of_time, 1, 0)
        timeout[i] = wp.where(out_of_time, 1, 0)
        valid[i] = wp.where(bad, 0, 1)
        for j in range(na):
            prev_action[i, j] = action[i, j]
        if high_alive[i] != 0:
            high_reward[i] = high_reward[i] + reward[i]
            if fail or out_of_time:
                high_alive[i] = 0
                high_done[i] = 1
                high_timeout[i] = wp.where(out_of_time, 1, 0)

    return advance_episode


@wp.kernel(enable_backward=False)
def begin_cpg_window(
    high_reward: wp.array(dtype=wp.float32),
    high_alive: wp.array(dtype=wp.int32),
    high_done: wp.array(dtype=wp.int32),
    high_timeout: wp.array(dtype=wp.int32),
):
    """A new high-level step: its reward sums the coming sub-steps, up to the first done."""
    i = wp.tid()
    high_reward[i] = 0.0
    high_alive[i] = 1
    high_done[i] = 0
    high_timeout[i] = 0
