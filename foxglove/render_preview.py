"""Renders docs/foxglove_layout.png: the layout's scene and plots, drawn by the project.

No Foxglove app runs on the build machine, so this draws from a recording what the
layout (foxglove/esail.json) shows: the tethers in ``esail_body`` at the last point
cloud, coloured by tension (turbo), and the three plots against simulation time
(in-plane libration per tether, remote-unit spin rate, tension at the hub). The
series come from `esail_ros.analysis.reader.read_run`, matplotlib draws them.

    python foxglove/render_preview.py RECORDING.mcap [--out docs/foxglove_layout.png]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib import cm, colors  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from esail_ros.analysis.reader import read_run  # noqa: E402


def render(recording: Path, out: Path) -> Path:
    """Draw the scene and the three plots of ``recording`` into ``out`` (PNG)."""
    run = read_run(recording)
    snaps = run.snapshots
    if snaps.t_s.size == 0:
        raise SystemExit(f"{recording}: no /esail/tethers/points to draw")
    last = snaps.t_s.size - 1
    rows = snaps.row_snapshot == last
    pos, tension = snaps.position_body_m[rows], snaps.tension_n[rows]
    tether, node = snaps.tether[rows], snaps.node[rows]
    # from 0 N: a min-max scale would colour rounding-level differences (Case E's
    # tethers are uniformly tensioned to ~1e-11 N at an instant)
    norm = colors.Normalize(vmin=0.0, vmax=max(float(np.nanmax(tension)), 1e-12))
    cmap = matplotlib.colormaps["turbo"]

    fig = plt.figure(figsize=(14, 7.5), dpi=100)
    grid = fig.add_gridspec(3, 5)
    ax3 = fig.add_subplot(grid[:, :3], projection="3d")
    for j in np.unique(tether):
        sel = tether == j
        order = np.argsort(node[sel])
        p, t = pos[sel][order], tension[sel][order]
        for k in range(len(p) - 1):  # each element in the colour of its tension
            ax3.plot(*p[k:k + 2].T, color=cmap(norm(0.5 * (t[k] + t[k + 1]))), lw=2)
        ax3.scatter(*p[-1], color="k", s=30)  # remote unit
        ax3.text(*p[-1], f"  RU {j + 1}", fontsize=8)
    ax3.scatter(0, 0, 0, color="grey", s=80, label="hub")
    reach = float(np.max(np.abs(pos[:, :2]))) * 1.05
    ax3.set(xlim=(-reach, reach), ylim=(-reach, reach), zlim=(-reach / 4, reach / 4),
            xlabel="x_b (m)", ylabel="y_b (m)", zlabel="z_b (m)")
    ax3.view_init(elev=35, azim=-60)
    ax3.set_title(f"/esail/tethers/points in esail_body at t = {snaps.t_s[last]:.1f} s, "
                  "colour: tension (N)", fontsize=10)
    fig.colorbar(cm.ScalarMappable(norm=norm, cmap=cmap), ax=ax3, shrink=0.6, pad=0.08,
                 label="tension (N)")

    t = run.t_s
    series = [("in-plane libration (rad)", run.libration_in_plane_rad, "tether"),
              ("remote-unit spin rate about Z_b (rad/s)", run.remote_unit_spin_rate_radps,
               "remote unit"),
              ("tension at the hub (N)", run.tension_hub_n, "tether")]
    for row, (title, values, label) in enumerate(series):
        ax = fig.add_subplot(grid[row, 3:])
        for j in range(values.shape[1]):
            ax.plot(t, values[:, j], lw=1, label=f"{label} {j + 1}")
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=4, loc="best")
        if row == len(series) - 1:
            ax.set_xlabel("simulation time (s)")
    fig.suptitle(f"{recording.name}: the Foxglove layout's scene and plots, rendered by "
                 "esail_ros (matplotlib)", fontsize=11)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("recording", type=Path)
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "foxglove_layout.png")
    args = ap.parse_args()
    print(render(args.recording, args.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
