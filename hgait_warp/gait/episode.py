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
        # Data in:
        action_in: wp.array2d(dtype=wp.float32),
        fell_in: wp.array(dtype=wp.int32),
        diverged_in: wp.array(dtype=wp.int32),
        # Data out:
        step_out: wp.array(dtype=wp.int32),
        prev_action_out: wp.array2d(dtype=wp.float32),
        terms_out: wp.array2d(dtype=wp.float32),
        reward_out: wp.array(dtype=wp.float32),
        done_out: wp.array(dtype=wp.int32),
        timeout_out: wp.array(dtype=wp.int32),
        valid_out: wp.array(dtype=wp.int32),
        high_reward_out: wp.array(dtype=wp.float32),
        high_alive_out: wp.array(dtype=wp.int32),
        high_done_out: wp.array(dtype=wp.int32),
        high_timeout_out: wp.array(dtype=wp.int32),
        diverged_count_out: wp.array(dtype=wp.int32),
    ):
        i = wp.tid()
        bad = diverged_in[i] != 0 or not wp.isfinite(reward_out[i])
        if bad:
            # A diverged world's numbers are garbage: zero them so no NaN reaches torch.
            reward_out[i] = 0.0
            for m in range(NUM_TERMS):
                terms_out[i, m] = 0.0
            wp.atomic_add(diverged_count_out, 0, 1)
        steps = step_out[i] + 1
        step_out[i] = steps
        fail = bad or fell_in[i] != 0
        out_of_time = steps >= episode_steps and not fail
        done_out[i] = wp.where(fail or out_of_time, 1, 0)
        timeout_out[i] = wp.where(out_of_time, 1, 0)
        valid_out[i] = wp.where(bad, 0, 1)
        for j in range(na):
            prev_action_out[i, j] = action_in[i, j]
        if high_alive_out[i] != 0:
            high_reward_out[i] = high_reward_out[i] + reward_out[i]
            if fail or out_of_time:
                high_alive_out[i] = 0
                high_done_out[i] = 1
                high_timeout_out[i] = wp.where(out_of_time, 1, 0)

    return advance_episode


@wp.kernel(enable_backward=False)
def begin_cpg_window(
    # Data out:
    high_reward_out: wp.array(dtype=wp.float32),
    high_alive_out: wp.array(dtype=wp.int32),
    high_done_out: wp.array(dtype=wp.int32),
    high_timeout_out: wp.array(dtype=wp.int32),
):
    """A new high-level step: its reward sums the coming sub-steps, up to the first done."""
    i = wp.tid()
    high_reward_out[i] = 0.0
    high_alive_out[i] = 1
    high_done_out[i] = 0
    high_timeout_out[i] = 0
