"""Figure for docs/node-model.md: the literal reading of the paper buckles a clamped rod, the balanced one does not.

Run: ``python benchmarks/fig_literal_buckling.py [out.png]`` (default docs/img/literal_buckling.png).
A 10-node clamped rod (L = 1 m, r = 1 cm, E = 10 GPa, rho = 700 kg/m^3), no gravity, no wind, no
damping, is nudged by 1 micrometre at its middle node and stepped with the paper's semi-implicit
Euler at half the balanced model's stable step. Panels: (a) largest displacement over time, (b) the
literal rod's shape at several instants, (c) eigenvalues of M^-1 K at rest for both readings.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from growth.atomic import atomic_output  # noqa: E402
from growth.nodes import cantilever  # noqa: E402
from sway.material import Material  # noqa: E402
from sway.model import ModelReading, build_model  # noqa: E402


def run(reading: ModelReading, steps: int, dt: float, nudge: np.ndarray):
    tree = cantilever(length=1.0, radius=0.01, segment_count=9)
    model = build_model(tree, Material(youngs_modulus=10e9, density=700.0), reading=reading, gravity=False)
    x = model.rest_position + nudge
    v = np.zeros_like(x)
    inv_m = (1.0 / model.node_mass)[1:, None]
    times, dev, shapes = [], [], []
    for s in range(steps):
        f = model.internal_force(x)
        v[1:] += f[1:] * inv_m * dt
        x[1:] += v[1:] * dt
        d = float(np.abs(x - model.rest_position).max())
        if not math.isfinite(d) or d > 2.0:
            break
        times.append((s + 1) * dt)
        dev.append(d)
        shapes.append(x.copy())
    return model, np.array(times), np.array(dev), shapes


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    out = Path(argv[0]) if argv else Path(__file__).resolve().parent.parent / "docs" / "img" / "literal_buckling.png"
    bal0 = build_model(cantilever(length=1.0, radius=0.01, segment_count=9),
                       Material(youngs_modulus=10e9, density=700.0), gravity=False)
    dt = 0.5 * 2.0 / math.sqrt(bal0.max_eigenvalue_estimate())
    nudge = np.zeros((10, 3))
    nudge[5, 0] = 1e-6
    steps = int(0.05 / dt)
    bal, tb, db, _ = run(ModelReading.BALANCED, steps, dt, nudge)
    lit, tl, dl, shapes = run(ModelReading.LITERAL, steps, dt, nudge)

    fig, ax = plt.subplots(1, 3, figsize=(10.5, 3.3), dpi=80)
    ax[0].semilogy(tb * 1e3, db, label="balanced")
    ax[0].semilogy(tl * 1e3, dl, label="literal (paper)")
    ax[0].set_xlabel("time [ms]")
    ax[0].set_ylabel("max displacement [m]")
    ax[0].set_title("(a) 1 um nudge, no wind")
    ax[0].legend(fontsize=8)
    picks = np.unique(np.linspace(0, len(shapes) - 1, 5).astype(int))
    for i in picks:
        s = shapes[i]
        ax[1].plot(s[:, 0], s[:, 2], "o-", ms=3, label=f"{tl[i] * 1e3:.1f} ms")
    ax[1].set_aspect("equal", adjustable="datalim")
    ax[1].set_xlabel("x [m]")
    ax[1].set_ylabel("z [m]")
    ax[1].set_title("(b) literal rod crumples")
    ax[1].legend(fontsize=7)
    for model, name, marker in ((bal, "balanced", "o"), (lit, "literal", "x")):
        k = model.stiffness_matrix().toarray()
        f = model.free_dof
        ev = np.linalg.eigvals(k[np.ix_(f, f)] / model.mass_matrix_diagonal[f][:, None])
        ax[2].plot(ev.real, ev.imag, marker, ms=4, label=name, alpha=0.7)
    ax[2].set_xscale("symlog", linthresh=1e4)
    ax[2].set_xticks([-1e6, -1e4, 1e4, 1e6, 1e8])
    ax[2].axvline(0.0, color="k", lw=0.5)
    ax[2].set_xlabel("Re eig(M^-1 K) [1/s^2]")
    ax[2].set_ylabel("Im")
    ax[2].set_title("(c) rest stiffness spectrum")
    ax[2].legend(fontsize=8)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_output(out, suffix=".png") as tmp:
        fig.savefig(tmp, format="png", dpi=80)
    plt.close(fig)
    print(f"wrote {out} ({out.stat().st_size / 1024:.0f} KiB); balanced max displacement {db.max():.2e} m over "
          f"{tb[-1] * 1e3:.1f} ms; literal reached {dl[-1]:.2e} m after {tl[-1] * 1e3:.1f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
