"""An independent re-implementation of the original test-set obstacle rule (ORIGINAL_IMPLEMENTATION.md
section 4.5), for statistical tests of the per-scenario sampler.

The original draws the obstacles of a whole batch of problems together: one candidate per
(problem, vehicle, slot), every invalid candidate redrawn each round, and the search window
widened by floor(3 f / 100) m, where f is *one counter for the whole batch* that grows only on
rounds in which the batch's number of invalid candidates did not fall. Then m of the N m
candidates of each problem are chosen at random.
"""

from __future__ import annotations

import numpy as np

from multinav.params import LayoutParams
from multinav.world.scenarios import obstacle_is_clear


def batch_obstacles(rng: np.random.Generator, starts: np.ndarray, targets: np.ndarray, m: int,
                    layout: LayoutParams) -> tuple[np.ndarray, list[int]]:
    """Obstacles (B, m, 3) for problems ``starts`` (B, N, 4), ``targets`` (B, N, 3), and the
    shared counter f of every redraw round."""
    batch, n = starts.shape[:2]
    direction = targets[..., :2] - starts[..., :2]
    length = np.linalg.norm(direction, axis=-1)
    unit = direction / length[..., None]
    left = np.stack([-unit[..., 1], unit[..., 0]], -1)
    # one candidate per (problem, vehicle, slot), flattened
    owner = np.repeat(np.arange(batch), n * m)
    vehicle = np.tile(np.repeat(np.arange(n), m), batch)

    def draw(index, widen):
        b, v = owner[index], vehicle[index]
        across = rng.uniform(0.0, layout.obstacle_lateral + widen, len(index))
        margin = layout.obstacle_longitudinal_margin + widen
        along = rng.uniform(-margin, length[b, v] + margin)
        radius = rng.uniform(layout.obstacle_radius.low, layout.obstacle_radius.high, len(index))
        centre = starts[b, v, :2] + along[:, None] * unit[b, v] + across[:, None] * left[b, v]
        return np.column_stack([centre, radius])

    def invalid(index, cand):
        bad = np.empty(len(index), bool)
        for b in np.unique(owner[index]):
            mine = owner[index] == b
            bad[mine] = ~obstacle_is_clear(cand[mine, :2], cand[mine, 2], starts[b], targets[b],
                                           layout.obstacle_clearance)
        return bad

    every = np.arange(batch * n * m)
    cand = draw(every, 0.0)
    bad = invalid(every, cand)
    stalled, previous, history = 0, int(bad.sum()), []
    while bad.any():
        history.append(stalled)
        redo = np.nonzero(bad)[0]
        widen = np.floor(layout.widen_step * stalled / layout.widen_every)
        cand[redo] = draw(redo, widen)
        bad[redo] = invalid(redo, cand[redo])
        now = int(bad.sum())
        stalled += now >= previous
        previous = now
    cand = cand.reshape(batch, n * m, 3)
    pick = np.stack([rng.choice(n * m, m, replace=False) for _ in range(batch)])
    return np.take_along_axis(cand, pick[..., None], 1), history
