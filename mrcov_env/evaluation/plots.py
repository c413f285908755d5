"""The thesis's figures (ch. 5) from :class:`~mrcov_env.evaluation.EpisodeResult` lists, as PNG.

- :func:`plot_coverage` — explored region ratio vs iteration, mean ± sd band per policy
  (thesis Figs 5.23/5.24);
- :func:`plot_mines` — mines found vs iteration (Figs 5.21/5.22);
- :func:`plot_distance` — distance travelled per robot, grouped bars (Figs 5.25/5.26);
- :func:`plot_full_coverage` — iterations to full coverage by robots x mines (Figs 5.27-5.29);
- :func:`plot_trajectories` — one episode's robot paths on the map;
- :func:`plot_gain_2d` / :func:`plot_gain_3d` — the information-gain field Phi;
- :func:`save_figures` — all of the above into a folder; :func:`save_video` — GIF or MP4.

The figures part of :mod:`mrcov_env.evaluation`, in a module of its own that the package does not
import, so that evaluating needs no plotting library: matplotlib is imported only when a figure is
drawn (``pip install mrcov[plot]``). Figures are built with ``matplotlib.figure.Figure`` (no
pyplot, no global backend switch: Agg renders them), so this works headless and does not disturb
an interactive session.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from mrcov_env.evaluation.metrics import EpisodeResult

__all__ = [
    "gain_field",
    "plot_coverage",
    "plot_distance",
    "plot_full_coverage",
    "plot_gain_2d",
    "plot_gain_3d",
    "plot_mines",
    "plot_trajectories",
    "save_figures",
    "save_video",
]

_DPI = 120
PathType = str | PathLike[str]


def _figure(**kwargs):
    try:
        from matplotlib.figure import Figure
    except ModuleNotFoundError as exc:
        raise ImportError(
            "mrcov_env.evaluation.plots needs matplotlib: pip install 'mrcov[plot]' "
            "(or pip install matplotlib)"
        ) from exc
    kwargs.setdefault("layout", "constrained")
    return Figure(**kwargs)


def _grid(n: int, width: float = 4.8, height: float = 4.2) -> tuple[int, int, tuple]:
    """Rows, columns (at most 3) and figure size for ``n`` panels."""
    cols = min(n, 3)
    rows = -(-n // cols)
    return rows, cols, (max(6.0, width * cols), height * rows)


def _save(fig, path: PathType) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=_DPI, bbox_inches="tight")
    return path


def _colour(i: int):
    from matplotlib import colormaps

    return colormaps["tab10"](i % 10)


def _groups(results: Iterable[EpisodeResult]) -> dict[str, list[EpisodeResult]]:
    """Results by label: the policy, or "policy · scenario" when there are several scenarios."""
    results = list(results)
    if not results:
        raise ValueError("no results to plot")
    several = len({r.scenario for r in results}) > 1
    out: dict[str, list[EpisodeResult]] = {}
    for r in results:
        out.setdefault(f"{r.policy} · {r.scenario}" if several else r.policy, []).append(r)
    return out


def _padded(curves: Sequence[np.ndarray]) -> np.ndarray:
    """(episodes, T) float: each curve held at its last value after its episode ended."""
    length = max(len(c) for c in curves)
    out = np.empty((len(curves), length))
    for i, c in enumerate(curves):
        out[i, : len(c)] = c
        out[i, len(c) :] = c[-1]
    return out


def _curve_plot(results, path, attr: str, ylabel: str, title: str, scale: float = 1.0) -> Path:
    fig = _figure(figsize=(7, 4.5))
    ax = fig.add_subplot()
    for i, (label, rs) in enumerate(_groups(results).items()):
        curves = _padded([getattr(r, attr) * scale for r in rs])
        mean, sd = curves.mean(axis=0), curves.std(axis=0)
        x = np.arange(curves.shape[1])
        ax.plot(x, mean, color=_colour(i), label=f"{label} (n={len(rs)})")
        if len(rs) > 1:
            ax.fill_between(x, mean - sd, mean + sd, color=_colour(i), alpha=0.2, linewidth=0)
    ax.set_xlabel("iteration")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize="small")
    return _save(fig, path)


def plot_coverage(results: Iterable[EpisodeResult], path: PathType) -> Path:
    """Explored region ratio vs iteration: mean curve and ± sd band per policy (Figs 5.23/5.24).
    Episodes that ended early are held at their final coverage."""
    return _curve_plot(
        results, path, "coverage", "explored region ratio (%)", "Explored region ratio", scale=100.0
    )


def plot_mines(results: Iterable[EpisodeResult], path: PathType) -> Path:
    """Mines found vs iteration: mean curve and ± sd band per policy (Figs 5.21/5.22)."""
    return _curve_plot(results, path, "mines_found_curve", "mines found", "Explored mine count")


def _bars(ax, groups: dict[str, list], xlabels: Sequence[str]) -> None:
    """Grouped bars: one bar per group label at each x; groups map label -> per-x value lists."""
    k = max(len(groups), 1)
    width = 0.8 / k
    x = np.arange(len(xlabels))
    for i, (label, per_x) in enumerate(groups.items()):
        has = np.array([len(v) > 0 for v in per_x], bool)  # no bar where no value
        means = np.array([np.mean(v) for v in per_x if len(v)])
        sds = np.array([np.std(v, ddof=1) if len(v) > 1 else 0.0 for v in per_x if len(v)])
        ax.bar(
            (x + (i - (k - 1) / 2) * width)[has],
            means,
            width,
            yerr=sds,
            capsize=3,
            color=_colour(i),
            label=label,
        )
    ax.set_xticks(x, list(xlabels))
    ax.set_xlim(-0.6, len(xlabels) - 0.4)
    from matplotlib.patches import Patch

    # explicit handles: an empty bar container (no value at all) would get a default colour
    ax.legend(
        handles=[Patch(color=_colour(i), label=label) for i, label in enumerate(groups)],
        fontsize="small",
    )
    ax.grid(alpha=0.3, axis="y")


def plot_distance(results: Iterable[EpisodeResult], path: PathType) -> Path:
    """Distance travelled per robot (mean ± sd over seeds), bars grouped by robot, one colour per
    policy; one panel per scenario (Figs 5.25/5.26)."""
    results = list(results)
    scenarios = list(dict.fromkeys(r.scenario for r in results))
    rows, cols, size = _grid(len(scenarios))
    fig = _figure(figsize=size)
    for j, scen in enumerate(scenarios):
        ax = fig.add_subplot(rows, cols, j + 1)
        rs = [r for r in results if r.scenario == scen]
        n = max(len(r.distance) for r in rs)
        groups: dict[str, list] = {}
        for r in rs:
            per = groups.setdefault(r.policy, [[] for _ in range(n)])
            for i, d in enumerate(r.distance):
                per[i].append(float(d))
        _bars(ax, groups, [f"robot {i}" for i in range(n)])
        ax.set_ylabel("distance travelled (m)")
        ax.set_title(f"Distance per robot — {scen}" if len(scenarios) > 1 else "Distance per robot")
    return _save(fig, path)


def plot_full_coverage(
    results: Iterable[EpisodeResult], path: PathType, metric: str = "t100"
) -> Path:
    """Iterations to full coverage (``metric``: t100, or t99 / t90 / t50) by number of mines, one
    panel per number of robots, one bar colour per policy (Figs 5.27-5.29). Bars are the mean
    over the seeds that reached the level; "k/n" is written above a bar when some seeds did not
    (and in place of the bar when none did)."""
    if metric not in ("t50", "t90", "t99", "t100"):
        raise ValueError(f"metric = {metric!r} is invalid: expected 't50', 't90', 't99' or 't100'")
    results = list(results)
    if not results:
        raise ValueError("no results to plot")
    robots = sorted({r.config.n_robots for r in results})
    rows, cols, size = _grid(len(robots))
    fig = _figure(figsize=size)
    policies = list(dict.fromkeys(r.policy for r in results))
    for j, n_rob in enumerate(robots):
        ax = fig.add_subplot(rows, cols, j + 1)
        rs = [r for r in results if r.config.n_robots == n_rob]
        mines = sorted({r.config.n_mines for r in rs})
        groups: dict[str, list] = {}
        counts: dict[str, list] = {}
        for p in policies:
            cells = [[r for r in rs if r.policy == p and r.config.n_mines == m] for m in mines]
            if not any(cells):
                continue
            groups[p] = [
                [getattr(r, metric) for r in c if getattr(r, metric) is not None] for c in cells
            ]
            counts[p] = [len(c) for c in cells]
        _bars(ax, groups, [str(m) for m in mines])
        k = max(len(groups), 1)
        width = 0.8 / k
        top = max(
            [
                np.mean(v) + (np.std(v, ddof=1) if len(v) > 1 else 0.0)
                for per in groups.values()
                for v in per
                if v
            ]
            or [1.0]
        )
        for i, p in enumerate(groups):
            for xi, (vals, total) in enumerate(zip(groups[p], counts[p], strict=True)):
                if total and len(vals) < total:
                    y = np.mean(vals) if vals else 0.0
                    ax.text(
                        xi + (i - (k - 1) / 2) * width,
                        y + 0.02 * top,
                        f"{len(vals)}/{total}",
                        ha="center",
                        va="bottom",
                        fontsize="x-small",
                    )
        ax.set_ylim(0, 1.15 * top)
        if not any(v for per in groups.values() for v in per):
            ax.text(
                0.5,
                0.5,
                f"no episode reached {metric[1:]} % coverage",
                ha="center",
                va="center",
                transform=ax.transAxes,
            )
        ax.set_xlabel("number of mines")
        ax.set_ylabel(f"iterations to {metric[1:]} % coverage")
        ax.set_title(f"{n_rob} robot{'s' if n_rob > 1 else ''}")
    return _save(fig, path)


def plot_trajectories(result: EpisodeResult, path: PathType) -> Path:
    """One episode on its map: robot paths (start ○, end ▲), obstacles, mines (found: filled red,
    missed: hollow grey)."""
    from mrcov_env.render import robot_colour

    cfg = result.config
    fig = _figure(figsize=(6.5, 6.5 * cfg.height / cfg.width + 0.5))
    ax = fig.add_subplot()
    margin = 0.02 * max(cfg.width, cfg.height)  # robots often run along the map's edge
    ax.set_xlim(-margin, cfg.width + margin)
    ax.set_ylim(-margin, cfg.height + margin)
    ax.set_aspect("equal")
    ax.add_patch(
        _rectangle(
            (0, 0),
            cfg.width,
            cfg.height,
            fill=False,
            edgecolor="0.4",
            linestyle="--",
            linewidth=0.8,
        )
    )
    if cfg.map_file is not None or result.free is not None:  # walls as the world blocks them
        from mrcov_env.core.generation import obstacle_mask

        walls = (~result.free if result.free is not None else obstacle_mask(cfg)).T
        ax.imshow(np.ma.masked_where(~walls, walls), origin="lower", cmap="Greys", vmin=0,
                  vmax=1.2, extent=(0, cfg.width, 0, cfg.height), interpolation="nearest")  # fmt: skip
    for x, y, r in cfg.obstacles:
        ax.add_patch(_circle((x, y), r, color="0.3"))
    found = result.mine_found_step >= 0
    if len(result.mines):
        ax.scatter(
            *result.mines[~found].T,
            s=12,
            facecolors="none",
            edgecolors="0.55",
            linewidths=0.8,
            label="mine missed",
            zorder=2,
        )
        ax.scatter(*result.mines[found].T, s=10, color="tab:red", label="mine found", zorder=2)
    pos = result.positions
    for i in range(pos.shape[1]):
        c = np.array(robot_colour(i)) / 255.0
        if c.min() > 0.9:  # the palette's white: invisible on a white background
            c = np.array([0.1, 0.1, 0.1])
        ax.plot(pos[:, i, 0], pos[:, i, 1], color=c, linewidth=1.0, label=f"robot {i}", zorder=3)
        ax.plot(*pos[0, i], "o", color=c, markeredgecolor="k", zorder=4)
        ax.plot(*pos[-1, i], "^", color=c, markeredgecolor="k", zorder=4)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(
        f"{result.policy} on {result.scenario}, seed {result.seed}: {result.steps} "
        f"iterations, {100 * result.final_coverage:.1f} % explored"
    )
    ax.legend(fontsize="x-small", loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return _save(fig, path)


def _circle(xy, r, **kwargs):
    from matplotlib.patches import Circle

    return Circle(xy, r, **kwargs)


def _rectangle(xy, w, h, **kwargs):
    from matplotlib.patches import Rectangle

    return Rectangle(xy, w, h, **kwargs)


def gain_field(source: Any) -> np.ndarray:
    """Phi as a (width, height) array indexed [ix, iy], from a ``WorldView`` (``.gain``), an
    :class:`EpisodeResult` (the static Gaussian plus the episode's final Phi_dynamic Gaussians,
    summed without the world's ±4 sigma cut-off) or an array."""
    if isinstance(source, EpisodeResult):
        cfg = source.config
        x = np.arange(cfg.width)[:, None] + 0.5
        y = np.arange(cfg.height)[None, :] + 0.5
        mx, my = cfg.gain_centre
        phi = np.exp(-((x - mx) ** 2 + (y - my) ** 2) / (2.0 * cfg.gain_sigma**2))
        for gx, gy, sigma, amp in source.gain_gaussians:
            phi = phi + amp * np.exp(-((x - gx) ** 2 + (y - gy) ** 2) / (2.0 * sigma**2))
        return phi
    if hasattr(source, "gain") and not isinstance(source, np.ndarray):
        return np.asarray(source.gain, np.float64)
    arr = np.asarray(source, np.float64)
    if arr.ndim != 2:
        raise ValueError(f"a gain field must be 2-D (width, height), got shape {arr.shape}")
    return arr


def plot_gain_2d(source: Any, path: PathType, title: str = "Information gain Φ") -> Path:
    """Phi as an image (x right, y up); ``source`` as for :func:`gain_field`."""
    phi = gain_field(source)
    fig = _figure(figsize=(6.5, 5.5))
    ax = fig.add_subplot()
    im = ax.imshow(phi.T, origin="lower", extent=(0, phi.shape[0], 0, phi.shape[1]), cmap="viridis")
    fig.colorbar(im, ax=ax, label="Φ")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title)
    return _save(fig, path)


def plot_gain_3d(
    source: Any, path: PathType, title: str = "Information gain Φ", max_points: int = 120
) -> Path:
    """Phi as a surface (``plot_surface``), sampled on at most ``max_points`` per axis."""
    phi = gain_field(source)
    step = max(1, int(np.ceil(max(phi.shape) / max_points)))
    sub = phi[::step, ::step]
    x, y = np.meshgrid(
        np.arange(phi.shape[0])[::step] + 0.5, np.arange(phi.shape[1])[::step] + 0.5, indexing="ij"
    )
    fig = _figure(figsize=(7, 5.5))
    ax = fig.add_subplot(projection="3d")
    ax.plot_surface(x, y, sub, cmap="viridis", linewidth=0, antialiased=True)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("Φ")
    ax.set_title(title)
    return _save(fig, path)


def slug(text: str) -> str:
    """A label as a file-name part: runs of other characters become "_"."""
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("_") or "x"


def save_figures(results: Iterable[EpisodeResult], out_dir: PathType) -> list[Path]:
    """The whole figure set into ``out_dir``: coverage.png, mines.png, distance.png,
    full_coverage.png, trajectories_<policy>[_<scenario>].png (each group's first episode) and
    gain_2d.png / gain_3d.png (Phi at the end of the first episode). Returns the paths."""
    results = list(results)
    out = Path(out_dir)
    paths = [
        plot_coverage(results, out / "coverage.png"),
        plot_mines(results, out / "mines.png"),
        plot_distance(results, out / "distance.png"),
        plot_full_coverage(results, out / "full_coverage.png"),
    ]
    several = len({r.scenario for r in results}) > 1
    seen = set()
    for r in results:
        key = (r.policy, r.scenario)
        if key in seen:
            continue
        seen.add(key)
        name = slug(r.policy) + (f"_{slug(r.scenario)}" if several else "")
        paths.append(plot_trajectories(r, out / f"trajectories_{name}.png"))
    first = results[0]
    title = f"Φ at the end of {first.policy}, seed {first.seed} ({first.scenario})"
    paths.append(plot_gain_2d(first, out / "gain_2d.png", title=title))
    paths.append(plot_gain_3d(first, out / "gain_3d.png", title=title))
    return paths


def save_video(frames: Sequence[np.ndarray], path: PathType, fps: float = 10.0) -> Path:
    """Write RGB ``frames`` (H, W, 3) uint8 as a GIF (``.gif``, imageio + Pillow) or an MP4
    (``.mp4``: imageio-ffmpeg if installed, else OpenCV's ``mp4v`` writer)."""
    path = Path(path)
    frames = [np.asarray(f, np.uint8) for f in frames]
    if not frames:
        raise ValueError("save_video: no frames (evaluate with record_video=True)")
    if fps <= 0:
        raise ValueError(f"fps = {fps!r} is invalid: expected a number > 0")
    path.parent.mkdir(parents=True, exist_ok=True)
    suffix = path.suffix.lower()
    if suffix == ".gif":
        try:
            import imageio.v3 as iio
        except ModuleNotFoundError as exc:
            raise ImportError("GIF output needs imageio: pip install 'mrcov[plot]'") from exc
        iio.imwrite(path, np.stack(frames), extension=".gif", duration=1000.0 / fps, loop=0)
        return path
    if suffix == ".mp4":
        import importlib.util

        if importlib.util.find_spec("imageio") and importlib.util.find_spec("imageio_ffmpeg"):
            import imageio.v3 as iio

            iio.imwrite(path, np.stack(frames), plugin="FFMPEG", fps=fps)
            return path
        import cv2  # no imageio-ffmpeg: OpenCV's own MP4 writer

        h, w = frames[0].shape[:2]
        writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
        if not writer.isOpened():
            raise RuntimeError(
                f"cannot write {path}: no MP4 encoder (pip install imageio-ffmpeg, or save a .gif)"
            )
        try:
            for f in frames:
                writer.write(cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
        finally:
            writer.release()
        return path
    raise ValueError(f"save_video: unsupported file type {path.suffix!r}: expected .gif or .mp4")
