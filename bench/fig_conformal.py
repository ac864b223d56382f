"""Figure: the conformal factor is constant on a round sphere and peaks on the tips of a star.

    python bench/fig_conformal.py          # writes docs/img/conformal_sphere.png
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

from canonforms.canon.conformal import conformal_factor, local_maxima  # noqa: E402
from canonforms.canon.meshops import icosphere  # noqa: E402

TIPS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1.0]])


def main(out="docs/img/conformal_sphere.png"):
    V, F = icosphere(4)
    d = V / np.linalg.norm(V, axis=1, keepdims=True)
    Vs = d * (1.0 + 1.5 * np.max(np.clip(d @ TIPS.T, 0, 1) ** 8, axis=1))[:, None]
    phi = conformal_factor(V, F)
    phis = conformal_factor(Vs, F)
    lo, hi = float(min(phi.min(), phis.min())), float(max(phi.max(), phis.max()))
    cmap = plt.get_cmap("viridis")
    fig = plt.figure(figsize=(10, 4.6))
    for k, (X, p, title) in enumerate(((V, phi, f"sphere: range of phi {np.ptp(phi):.1e}"),
                                        (Vs, phis, f"star: range of phi {np.ptp(phis):.2f}"))):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        col = cmap((p[F].mean(axis=1) - lo) / (hi - lo))
        ax.add_collection3d(Poly3DCollection(X[F], facecolors=col, edgecolor="none"))
        if k == 1:
            mx = local_maxima(p, F)[:6]
            ax.scatter(*X[mx].T * 1.03, color="red", s=25, depthshade=False, label="top 6 2-ring maxima")
            ax.legend(loc="lower left", fontsize=8)
        r = np.abs(X).max()
        ax.set_xlim(-r, r), ax.set_ylim(-r, r), ax.set_zlim(-r, r)
        ax.set_box_aspect((1, 1, 1))
        ax.view_init(elev=25, azim=35)
        ax.set_axis_off()
        ax.set_title(title, fontsize=10)
    sm = plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(lo, hi))
    fig.colorbar(sm, ax=fig.axes, shrink=0.7, label="conformal factor phi (one colour scale)")
    fig.suptitle("Conformal factor (Ben-Chen & Gotsman 2008), icosphere 2,562 vertices")
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    print(out)


if __name__ == "__main__":
    main()
