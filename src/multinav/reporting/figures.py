"""Figures of the report: scenes, trajectories with collision markers, an episode GIF, the
A-GNN's attention heatmaps and a sweep's curve.

Drawing follows the original's conventions (ORIGINAL_IMPLEMENTATION.md section 8): vehicles are
filled 1.0 x 2.5 m rectangles with a heading arrow, targets dash-dot outlines, obstacles filled
discs; trajectories are coloured per vehicle and the states in collision carry red dots. Unlike
the original, the palette cycles, so any number of vehicles can be drawn.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib import animation  # noqa: E402
from matplotlib.patches import Circle, Polygon  # noqa: E402

from multinav.world.geometry import Footprint  # noqa: E402

PALETTE = ("#1b1b1b", "#b2182b", "#1a9850", "#2166ac", "#8c8c00", "#018571", "#762a83", "#7f7f7f")


def colour(i: int) -> str:
    return PALETTE[i % len(PALETTE)]


def collision_states(states: np.ndarray, obstacles: np.ndarray, footprint: Footprint) -> np.ndarray:
    """(T + 1, N) whether each vehicle is in contact with another vehicle or a disc at each state."""
    poses = states[..., :3]
    hit = footprint.vehicle_collisions(poses).any(-1)
    if len(obstacles):
        hit |= footprint.obstacle_collisions(
            poses, np.broadcast_to(obstacles, (len(states), *obstacles.shape))
        ).any(-1)
    return hit


def draw_scene(
    ax,
    poses: np.ndarray,
    targets: np.ndarray,
    obstacles: np.ndarray,
    footprint: Footprint,
    *,
    artists: list | None = None,
) -> list:
    """Vehicles at ``poses`` (N, 3), their targets and the obstacles; returns the vehicle artists."""
    for o in obstacles:
        ax.add_patch(Circle(o[:2], o[2], color="#9e9e9e", zorder=1))
    for i, t in enumerate(targets):
        ax.add_patch(
            Polygon(footprint.corners(t), closed=True, fill=False, ls="-.", lw=1.2, ec=colour(i), zorder=2)
        )
    out = []
    for i, p in enumerate(poses):
        body = Polygon(footprint.corners(p), closed=True, fc=colour(i), ec="none", zorder=4)
        ax.add_patch(body)
        out.append(body)
    return out


def _frame(ax, states: np.ndarray, targets: np.ndarray, obstacles: np.ndarray, margin: float = 5.0) -> None:
    pts = np.concatenate([states[..., :2].reshape(-1, 2), targets[:, :2], obstacles[:, :2].reshape(-1, 2)])
    lo, hi = pts.min(0) - margin, pts.max(0) + margin
    half = (hi - lo).max() / 2
    mid = (hi + lo) / 2
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_aspect("equal")
    ax.tick_params(labelsize=7)


def plot_trajectories(
    ax, states: np.ndarray, targets: np.ndarray, obstacles: np.ndarray, footprint: Footprint, title: str = ""
) -> int:
    """One episode: paths per vehicle, start and final poses, red dots at collisions.

    Returns the number of (state, vehicle) pairs in collision."""
    draw_scene(ax, states[-1, :, :3], targets, obstacles, footprint)
    for i in range(states.shape[1]):
        ax.plot(states[:, i, 0], states[:, i, 1], color=colour(i), lw=1.3, zorder=3)
        ax.add_patch(
            Polygon(footprint.corners(states[0, i, :3]), closed=True, fill=False, ec=colour(i), zorder=3)
        )
    hit = collision_states(states, obstacles, footprint)
    t, i = np.nonzero(hit)
    ax.scatter(states[t, i, 0], states[t, i, 1], s=9, color="red", zorder=5, label="collision")
    _frame(ax, states, targets, obstacles)
    ax.set_title(title, fontsize=9)
    return int(hit.sum())


def trajectory_comparison(
    episodes: Mapping[str, tuple[np.ndarray, np.ndarray, np.ndarray]],
    footprint: Footprint,
    path: str | Path,
    suptitle: str = "",
) -> Path:
    """The same scenario under several controllers, one panel each (``name -> (states, targets,
    obstacles)``)."""
    n = len(episodes)
    cols = min(n, 4)
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 3.6 * rows), dpi=110, squeeze=False)
    for ax, (name, (states, targets, obstacles)) in zip(axes.flat, episodes.items()):
        hits = plot_trajectories(ax, states, targets, obstacles, footprint)
        ax.set_title(f"{name}: {hits} collision states", fontsize=9)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    if suptitle:
        fig.suptitle(suptitle, fontsize=10)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path)
    plt.close(fig)
    return path


def episode_gif(
    states: np.ndarray,
    targets: np.ndarray,
    obstacles: np.ndarray,
    footprint: Footprint,
    path: str | Path,
    *,
    title: str = "",
    interval_ms: int = 100,
    every: int = 1,
) -> Path:
    """An animation of one episode (Pillow GIF, one frame per ``every`` states)."""
    fig, ax = plt.subplots(figsize=(5, 5), dpi=80)
    _frame(ax, states, targets, obstacles)
    ax.set_title(title, fontsize=9)
    bodies = draw_scene(ax, states[0, :, :3], targets, obstacles, footprint)
    trails = [ax.plot([], [], color=colour(i), lw=1.0)[0] for i in range(states.shape[1])]
    hit = collision_states(states, obstacles, footprint)
    frames = list(range(0, len(states), every))
    if frames[-1] != len(states) - 1:
        frames.append(len(states) - 1)

    def update(t: int):
        for i, (body, trail) in enumerate(zip(bodies, trails)):
            body.set_xy(footprint.corners(states[t, i, :3]))
            body.set_edgecolor("red" if hit[t, i] else "none")
            body.set_linewidth(2.0)
            trail.set_data(states[: t + 1, i, 0], states[: t + 1, i, 1])
        return [*bodies, *trails]

    anim = animation.FuncAnimation(fig, update, frames=frames, interval=interval_ms, blit=False)
    path = Path(path)
    anim.save(path, writer=animation.PillowWriter(fps=max(1, round(1000 / interval_ms))))
    plt.close(fig)
    return path


def attention_heatmaps(
    states: np.ndarray,
    targets: np.ndarray,
    obstacles: np.ndarray,
    logits: np.ndarray,
    footprint: Footprint,
    path: str | Path,
    times: Sequence[int],
    *,
    limit: float = 2.5,
) -> Path:
    """Attention logits over time beside the scene.

    ``logits`` (T + 1, N, N + M) holds, for every state, the mean over the graph layers of the
    pre-softmax logit of receiving vehicle i (row) on source j (column: vehicles, then
    obstacles); non-edges (the diagonal) are 0, as in the original's viewer (grey map, -2.5..2.5).
    """
    n, m = states.shape[1], len(obstacles)
    fig, axes = plt.subplots(2, len(times), figsize=(2.9 * len(times), 5.8), dpi=110, squeeze=False)
    labels = [f"v{i}" for i in range(n)] + [f"o{j}" for j in range(m)]
    image = None
    for k, t in enumerate(times):
        scene = axes[0, k]
        draw_scene(scene, states[t, :, :3], targets, obstacles, footprint)
        for i in range(n):
            scene.plot(states[: t + 1, i, 0], states[: t + 1, i, 1], color=colour(i), lw=1.0)
        _frame(scene, states, targets, obstacles)
        scene.set_title(f"step {t}", fontsize=9)
        heat = axes[1, k]
        image = heat.imshow(logits[t], cmap="gray", vmin=-limit, vmax=limit)
        heat.set_xticks(range(n + m), labels, fontsize=7)
        heat.set_yticks(range(n), labels[:n], fontsize=7)
        for tick, c in zip(heat.get_xticklabels(), [colour(i) for i in range(n)] + ["#9e9e9e"] * m):
            tick.set_color(c)
        for tick, c in zip(heat.get_yticklabels(), [colour(i) for i in range(n)]):
            tick.set_color(c)
    fig.colorbar(image, ax=axes[1, :].tolist(), shrink=0.8, label="mean attention logit")
    path = Path(path)
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)
    return path


def sweep_curve(result: dict, out: Path, display: dict[str, str] | None = None) -> Path:
    """A sweep (:func:`multinav.reporting.sweep.sweep`): its metric against the swept key's value,
    one line per model, error bars where a value has several points; the values must be numbers."""
    values = result["values"]
    if result.get("others"):
        raise ValueError(f"the points also differ in {', '.join(result['others'])}: no single curve")
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        raise ValueError(f"{result['key']} takes values that are not numbers: no figure")
    display = display or {}
    fig, ax = plt.subplots(figsize=(6, 4))
    for model in result["models"]:
        cells = [result["cells"][v][model] for v in values]
        xs = [v for v, c in zip(values, cells, strict=True) if c.mean is not None]
        kept = [c for c in cells if c.mean is not None]
        if kept:
            ax.errorbar(xs, [c.mean for c in kept], yerr=[c.sd for c in kept], marker="o", capsize=3,
                        label=display.get(model, model))  # fmt: skip
    ax.set_xlabel(result["key"])
    ax.set_ylabel(result["metric"])
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out
