"""``fayet_identify --plot``: the estimate per window with its ±2σ bands, as a PNG."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:  # the offline module reads bags (rosbags): not needed by the node
    from fayet_ros.pipeline.identification import Identification

__all__ = ['plot']


def plot(res: Identification, path: str) -> None:
    """Mass [kg], COM [mm] and the inertia's diagonal about the COM [kg m²] per window, each
    with its ±2σ band, the truth when known and a dotted line where the quantity became
    identified; a PNG at path. The plot reads the estimates made: it changes none of them
    (the final estimate is the same cold solve with or without windows). Raises ValueError
    when there is nothing to plot."""
    import matplotlib  # only here: slow to import, and optional

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    made = [e for e in res.history if e.parameters is not None]
    if not made:
        raise ValueError('nothing to plot: no estimate was made')
    t0 = made[0].stamp
    t = np.array([(e.stamp - t0) * 1e-9 for e in made])
    params = [e.parameters for e in made if e.parameters is not None]
    # (title, unit, values (n, k), std (n, k), labels, the group of Uncertainty.identified)
    mass = np.array([[q.mass] for q in params])
    com = 1e3 * np.array([q.com for q in params])
    inertia = np.array([np.diag(q.inertia) for q in params])
    nan = np.full(3, np.nan)
    std = [
        (u.std_mass, 1e3 * u.std_com, np.diag(u.std_inertia))
        if u is not None
        else (np.nan, nan, nan)
        for u in (e.uncertainty for e in made)
    ]
    rows = [
        ('mass', 'kg', mass, np.array([[s[0]] for s in std]), ['m'], 'mass'),
        ('centre of mass', 'mm', com, np.array([s[1] for s in std]), ['x', 'y', 'z'], 'com'),
        ('inertia about the COM', 'kg m²', inertia, np.array([s[2] for s in std]),
         ['Ixx', 'Iyy', 'Izz'], 'inertia'),
    ]  # fmt: skip
    truth = res.truth
    true_values: list[NDArray[np.float64]] | None = (
        None
        if truth is None
        else [np.array([truth.mass]), 1e3 * np.asarray(truth.com), np.diag(truth.inertia)]
    )
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 9))
    for r, (ax, (title, unit, values, sigma, labels, group)) in enumerate(
        zip(axes, rows, strict=True)
    ):
        for i, label in enumerate(labels):
            color = f'C{i}'
            ax.plot(t, values[:, i], color=color, label=label)
            band = np.isfinite(sigma[:, i])
            ax.fill_between(
                t, values[:, i] - 2 * sigma[:, i], values[:, i] + 2 * sigma[:, i],
                where=band, color=color, alpha=0.2, lw=0,
            )  # fmt: skip
            if true_values is not None:
                ax.axhline(true_values[r][i], color=color, ls='--', lw=0.8)
        when = next(
            (
                tk
                for tk, e in zip(t, made, strict=True)
                if e.uncertainty and e.uncertainty.identified[group]
            ),
            None,
        )
        if when is not None:
            ax.axvline(when, color='k', ls=':', lw=1.0, label=f'identified at {when:.1f} s')
        ax.set_ylabel(f'{title} [{unit}]')
        ax.legend(loc='best', fontsize='small')
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel('data time since the first estimate [s]')
    note = ', dashed: the truth' if truth is not None else ''
    fig.suptitle(
        f'fayet_identify: the estimate per window, ±2σ shaded{note} ({res.samples} samples)'
    )
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
