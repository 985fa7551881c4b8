"""The paper's figures from the analysed trials (matplotlib, Agg backend: no display).

Each ``fig_*`` function writes one PNG and returns its path, or raises
:class:`FigureSkipped` with the reason when the campaign holds no data for it (the report
lists skipped figures with their reason instead of drawing an empty plot).

- Fig. 4: per ballast (rows), Delta x(t) and Delta theta(t), passive against the bladder
  (mean line, standard-deviation band).
- Fig. 3a: omega(t) of a passive trial from the IMU and from the pose, with the thresholds.
- Fig. 3b: total rotation against omega_start, plus the "ON" bar (and the passive level),
  mean and standard deviation.
- Fig. 3c: total rotation over (omega_start, t0), one point per trial.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402 - after choosing the backend
import numpy as np  # noqa: E402

from sgi_analysis.aggregate import ConditionStats  # noqa: E402
from sgi_analysis.errors import AnalysisError  # noqa: E402
from sgi_analysis.metrics import TrialResult  # noqa: E402

DPI = 120
PAPER_OPTIMUM_DPS = 70.0


class FigureSkipped(AnalysisError):
    """No data for a figure; the message says which data is missing."""


def _band(ax, stats: ConditionStats, curve: str, label: str, color: str) -> None:
    mean = stats.curves_mean[curve]
    std = stats.curves_std[curve]
    ax.plot(stats.t_s, mean, color=color, lw=1.8, label=f'{label} (n={stats.n})')
    ax.fill_between(stats.t_s, mean - std, mean + std, color=color, alpha=0.25, lw=0)


def _bladder_condition(members: Sequence[ConditionStats]) -> ConditionStats | None:
    """The "with bladder" condition of a ballast: threshold nearest 70 deg/s, else ON."""
    thresholds = [s for s in members if s.condition['mode'] == 'threshold']
    if thresholds:
        return min(thresholds,
                   key=lambda s: abs((s.condition['omega_start_dps'] or 0) - PAPER_OPTIMUM_DPS))
    ons = [s for s in members if s.condition['mode'] == 'on']
    return ons[0] if ons else None


def fig4(stats: Sequence[ConditionStats], path: Path) -> Path:
    """Trajectories (Delta x) and rotations with and without the bladder, per ballast."""
    by_ballast: dict[object, list[ConditionStats]] = {}
    for s in stats:
        if not s.condition.get('side_wall'):
            by_ballast.setdefault(s.condition['ballast_units'], []).append(s)
    rows = []
    for ballast in sorted(by_ballast, key=lambda b: (b is None, b)):
        members = by_ballast[ballast]
        passive = next((s for s in members if s.condition['mode'] == 'off'), None)
        active = _bladder_condition(members)
        if passive is not None or active is not None:
            rows.append((ballast, passive, active))
    if not rows:
        raise FigureSkipped('Fig. 4 needs passive or bladder trials without the side wall')
    fig, axes = plt.subplots(len(rows), 2, figsize=(10, 3.2 * len(rows)), squeeze=False)
    for (ballast, passive, active), (ax_x, ax_t) in zip(rows, axes, strict=True):
        for cond, color, name in ((passive, 'tab:gray', 'bladder off'),
                                  (active, 'tab:purple', None)):
            if cond is None:
                continue
            label = name or f'bladder {cond.label.split(" ", 1)[1]}'
            theta = 'theta_pose_deg' if 'theta_pose_deg' in cond.curves_mean \
                else 'theta_imu_deg'
            _band(ax_t, cond, theta, label, color)
            if 'dx_cm' in cond.curves_mean:
                _band(ax_x, cond, 'dx_cm', label, color)
        for ax in (ax_x, ax_t):
            ax.axhline(0.0, color='k', lw=0.6)
            ax.set_xlabel('t since release (s)')
            ax.grid(alpha=0.3)
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=8, loc='best')
        ax_x.set_ylabel(r'$\Delta x$ (cm, left < 0)')
        ax_t.set_ylabel(r'$\Delta\theta$ (deg, CCW > 0)')
        ax_x.set_title(f'{ballast} ballast unit(s): trajectory', fontsize=10)
        ax_t.set_title(f'{ballast} ballast unit(s): rotation', fontsize=10)
        if not ax_x.get_legend_handles_labels()[0]:
            ax_x.text(0.5, 0.5, 'no pose in these bags', ha='center', va='center',
                      transform=ax_x.transAxes)
    fig.suptitle('Fig. 4 form: mean with standard-deviation band', fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def fig3a(results: Sequence[TrialResult], thresholds_dps: Sequence[float], path: Path) -> Path:
    """omega(t) of a passive trial, IMU against pose, with the thresholds as dotted lines."""
    passive = [r for r in results if r.metrics.mode == 'off']
    if not passive:
        raise FigureSkipped('Fig. 3a needs a passive (mode off) trial')
    # Prefer 2 ballast units (the paper's) and a trial with a pose.
    passive.sort(key=lambda r: (r.metrics.ballast_units != 2, r.series.pose_t_s.size == 0))
    trial = passive[0]
    s = trial.series
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(s.t_s, np.abs(s.omega_dps), color='tab:blue', lw=1.2, label='IMU (gyro z)')
    if s.pose_t_s.size:
        ax.plot(s.pose_t_s, np.abs(s.omega_pose_dps), color='tab:orange', lw=1.2, ls='--',
                label='pose (d theta / dt)')
    for value in sorted(set(thresholds_dps)):
        ax.axhline(value, color='k', ls=':', lw=1.0)
        ax.text(s.t_s[-1], value, f' {value:g}', va='center', fontsize=8)
    ax.set_xlabel('t since release (s)')
    ax.set_ylabel(r'$|\omega|$ (deg/s)')
    ax.set_title(f'Fig. 3a form: passive trial {trial.metrics.trial_id} '
                 f'({trial.metrics.condition})', fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def fig3b(stats: Sequence[ConditionStats], path: Path) -> Path:
    """Total rotation (mean, std) against omega_start, the "ON" bar and the passive level."""
    candidates = [s for s in stats if not s.condition.get('side_wall')]
    ballasts = {s.condition['ballast_units'] for s in candidates
                if s.condition['mode'] == 'threshold'}
    if not ballasts:
        raise FigureSkipped('Fig. 3b needs threshold trials')
    ballast = 2 if 2 in ballasts else sorted(ballasts, key=lambda b: (b is None, b))[0]
    members = [s for s in candidates if s.condition['ballast_units'] == ballast]
    bars = sorted((s for s in members if s.condition['mode'] == 'threshold'),
                  key=lambda s: s.condition['omega_start_dps'])
    bars += [s for s in members if s.condition['mode'] == 'on']
    labels = [f'{s.condition["omega_start_dps"]:g}' if s.condition['mode'] == 'threshold'
              else 'ON' for s in bars]
    means = [s.metrics['rotation_deg'][0] for s in bars]
    stds = [s.metrics['rotation_deg'][1] for s in bars]
    fig, ax = plt.subplots(figsize=(7, 4))
    x = np.arange(len(bars))
    colors = ['tab:purple' if lab != 'ON' else 'tab:red' for lab in labels]
    ax.bar(x, means, yerr=stds, color=colors, capsize=4, ecolor='k')
    for xi, s in zip(x, bars, strict=True):
        ax.text(xi, 0, f'n={s.n}', ha='center', va='bottom', fontsize=7, color='w')
    passive = next((s for s in members if s.condition['mode'] == 'off'), None)
    if passive is not None:
        mean, std, _n = passive.metrics['rotation_deg']
        ax.axhline(mean, color='tab:gray', ls='--', label=f'bladder off {mean:.1f} deg')
        ax.axhspan(mean - std, mean + std, color='tab:gray', alpha=0.2, lw=0)
        ax.legend(fontsize=8)
    ax.axhline(0.0, color='k', lw=0.6)
    if any(m is not None and m < 0 for m in means):
        # Inset as the paper's: the module of the mean rotation (only informative when
        # some condition over-compensates, i.e. rotates clockwise).
        inset = ax.inset_axes([0.08, 0.55, 0.3, 0.35])
        inset.bar(x, np.abs(means), color=colors)
        inset.set_xticks(x, labels, fontsize=6)
        inset.tick_params(axis='y', labelsize=6)
        inset.set_title('|rotation| (deg)', fontsize=7)
    ax.set_xticks(x, labels)
    ax.set_xlabel(r'$|\omega|_{start}$ (deg/s)')
    ax.set_ylabel('total rotation (deg, CCW > 0)')
    ax.set_title(f'Fig. 3b form: {ballast} ballast unit(s), mean and standard deviation',
                 fontsize=10)
    ax.grid(axis='y', alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def fig3c(results: Sequence[TrialResult], path: Path) -> Path:
    """Total rotation of each threshold trial over (omega_start, t0)."""
    points = [(r.metrics.omega_start_dps, r.metrics.t0_s, r.metrics.rotation_deg)
              for r in results if r.metrics.mode == 'threshold'
              and r.metrics.t0_s is not None and not r.metrics.side_wall]
    if not points:
        raise FigureSkipped('Fig. 3c needs threshold trials that triggered')
    w, t0, rot = (np.array(v, dtype=float) for v in zip(*points, strict=True))
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    sc = ax.scatter(w, t0, c=rot, cmap='coolwarm', s=60, edgecolors='k',
                    vmin=-max(abs(rot).max(), 1.0), vmax=max(abs(rot).max(), 1.0))
    fig.colorbar(sc, ax=ax, label='total rotation (deg, CCW > 0)')
    ax.set_xlabel(r'$|\omega|_{start}$ (deg/s)')
    ax.set_ylabel(r'$t_0$ (s since release)')
    ax.set_title('Fig. 3c form: total rotation over (omega_start, t0)', fontsize=10)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def whatif_figure(omega_start_dps: Sequence[float], t0_s: Sequence[float | None],
                  title: str, path: Path) -> Path:
    """t0 against omega_start of a what-if table (omega values that never trigger: marked)."""
    fig, ax = plt.subplots(figsize=(6.5, 4))
    w = np.array(omega_start_dps, dtype=float)
    t0 = np.array([np.nan if v is None else v for v in t0_s], dtype=float)
    ax.plot(w, t0, 'o-', color='tab:purple', label='would trigger')
    never = np.isnan(t0)
    if never.any():
        ax.plot(w[never], np.zeros(int(never.sum())), 'x', color='tab:red',
                label='never triggers')
    ax.set_xlabel(r'$|\omega|_{start}$ (deg/s)')
    ax.set_ylabel(r'$t_0$ (s since release)')
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path
