"""The comparison report: algorithms side by side on one flight, as the paper's Figs. 11-18,
a metrics table, perception metrics and the OMCT. matplotlib is imported here only."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from cueing.filters import biquad_filter, design_highpass2
from cueing.params import CueingParams
from cueing.offline import simulate
from cueing.types import CueFrame, MotionSample
from cueing.evaluation import markdown as md

DEG = 180.0 / math.pi


@dataclass(frozen=True)
class Run:
    name: str
    params: CueingParams
    frames: list[CueFrame]

    def col(self, attr: str, i: int | None = None) -> np.ndarray:
        if i is None:
            return np.array([getattr(f, attr) for f in self.frames], dtype=float)
        return np.array([getattr(f, attr)[i] for f in self.frames], dtype=float)

    @property
    def t(self) -> np.ndarray:
        return np.array([f.t_s for f in self.frames])


def run_algorithms(samples: Sequence[MotionSample], params_by_name: Mapping[str, CueingParams]) -> list[Run]:
    """Each algorithm's run: :func:`cueing.pipeline.simulate`'s frames, on the compiled chain where
    it runs the algorithm (:func:`cueing.offline.simulate`)."""
    return [Run(name, p, simulate(p, samples)[1]) for name, p in params_by_name.items()]


def onset_reference(run: Run, axis: int) -> np.ndarray:
    """The high-passed reference specific force (the paper's onset cue) on axis 0 (x) or 1 (y)."""
    p = run.params
    c = design_highpass2(p.sf_highpass_radps, p.sf_highpass_damping, p.dt_s)
    ref = run.col("ref_specific_force_mps2", axis)
    hp, _ = biquad_filter(c, ref - ref[0])
    return hp


def tangential_cue(run: Run, axis: int) -> np.ndarray:
    """The tangential specific force at the head: ``-l alpha_pitch`` (x) or ``+l alpha_roll`` (y)."""
    l = run.params.head_offset_m
    return -l * run.col("cab_accel_radps2", 1) if axis == 0 else l * run.col("cab_accel_radps2", 2)


def segmental_error(t: np.ndarray, err: np.ndarray, segment_s: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """RMS of ``err`` per ``segment_s`` window (paper Figs. 13-14)."""
    edges = np.arange(t[0], t[-1] + segment_s, segment_s)
    centres, values = [], []
    for a, b in zip(edges[:-1], edges[1:]):
        m = (t >= a) & (t < b)
        if m.any():
            centres.append(0.5 * (a + b))
            values.append(float(np.sqrt(np.mean(err[m] ** 2))))
    return np.array(centres), np.array(values)


def metrics_table(runs: Sequence[Run]) -> list[dict]:
    """Per algorithm: onset error by the paper's measure, whole specific force, rates, limits, KKT cases."""
    rows = []
    for run in runs:
        row: dict = {"algorithm": run.name}
        for ax, name in ((0, "x"), (1, "y")):
            hp = onset_reference(run, ax)
            tang = tangential_cue(run, ax)
            row[f"onset_rmse_{name}_mps2"] = float(np.sqrt(np.mean((tang - hp) ** 2)))
            row[f"onset_corr_{name}"] = float(np.corrcoef(tang, hp)[0, 1]) if np.std(tang) > 0 and np.std(hp) > 0 else None
            ref = run.col("ref_specific_force_mps2", ax)
            cab = run.col("cab_specific_force_mps2", ax)
            row[f"whole_f{name}_rmse_mps2"] = float(np.sqrt(np.mean((cab - ref) ** 2)))
        for i, name in enumerate("pqr"):
            row[f"{name}_rmse_degps"] = float(np.sqrt(np.mean((run.col("cab_omega_radps", i) - run.col("ref_omega_radps", i)) ** 2))) * DEG
        bounds = run.params.angle_bounds_rad
        for i, name in enumerate(("yaw", "pitch", "roll")):
            row[f"{name}_used_pct"] = 100.0 * float(np.max(np.abs(run.col("cab_rad", i)))) / bounds[i]
        cases = np.array([f.kkt_case for f in run.frames])
        for i, name in enumerate(("yaw", "pitch", "roll")):  # ticks in KKT case 1/2/3 (interior / angle bound / rate bound)
            row[f"kkt_{name}"] = "/".join(str(int(np.sum(cases[:, i] == c))) for c in (1, 2, 3))
        limits = [f.limit_active for f in run.frames]
        row["limited_ticks"] = int(sum(1 for lim in limits if any(lim)))
        row["ticks"] = len(run.frames)
        rows.append(row)
    return rows


def _cell(v) -> str:
    """A table cell: floats to 3 decimals, a figure that could not be measured in words."""
    if v is None:
        return "not measurable"
    if isinstance(v, float):
        return f"{v:.3f}" if math.isfinite(v) else "not measurable"
    return str(v)


def table_markdown(rows: Sequence[dict]) -> str:
    """Every measure of :func:`metrics_table`, one column each (the report's details table)."""
    return "\n".join(md.table(list(rows[0]), ([_cell(v) for v in r.values()] for r in rows)))


#: the summary table's columns: (heading with its unit, the cell of a :func:`metrics_table` row)
SUMMARY_COLUMNS: tuple[tuple[str, "object"], ...] = (
    ("algorithm", lambda r: r["algorithm"]),
    ("onset error x (m/s²)", lambda r: f"{r['onset_rmse_x_mps2']:.3f}"),
    ("onset error y (m/s²)", lambda r: f"{r['onset_rmse_y_mps2']:.3f}"),
    ("force error x (m/s²)", lambda r: f"{r['whole_fx_rmse_mps2']:.3f}"),
    ("force error y (m/s²)", lambda r: f"{r['whole_fy_rmse_mps2']:.3f}"),
    ("rate error p/q/r (deg/s)", lambda r: f"{r['p_rmse_degps']:.1f} / {r['q_rmse_degps']:.1f} / {r['r_rmse_degps']:.1f}"),
    ("peak yaw/pitch/roll (% of bound)", lambda r: f"{r['yaw_used_pct']:.0f} / {r['pitch_used_pct']:.0f} / {r['roll_used_pct']:.0f}"),
    ("limited (% of ticks)", lambda r: f"{100.0 * r['limited_ticks'] / max(r['ticks'], 1):.1f}"),
)

#: what the summary table's columns mean (printed under it)
SUMMARY_NOTE = (
    "RMS over the flight. onset: the tangential cue at the head against the high-passed reference (paper Figs. 11-14); "
    "force: the whole specific force at the head, gravity included; rate: cab against aircraft body rates; "
    "peak: the largest angle as a share of the rig's bound; limited: ticks a platform limit shaped."
)


def summary_markdown(rows: Sequence[dict]) -> str:
    """The comparison at a glance: :data:`SUMMARY_COLUMNS` (8), units in the headings."""
    return "\n".join(md.table([h for h, _ in SUMMARY_COLUMNS], ([cell(r) for _, cell in SUMMARY_COLUMNS] for r in rows)))


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def write_figures(runs: Sequence[Run], outdir: Path) -> list[Path]:
    """The paper's Figs. 11-18 for these runs (the first is the baseline, usually classical)."""
    plt = _plt()
    outdir.mkdir(parents=True, exist_ok=True)
    written = []
    t = runs[0].t

    def save(fig, name):
        path = outdir / name
        fig.tight_layout()
        fig.savefig(path, dpi=90)
        plt.close(fig)
        written.append(path)

    for fig_no, ax_i, label in ((11, 0, "x"), (12, 1, "y")):
        fig, axs = plt.subplots(len(runs) + 1, 1, figsize=(10, 2.2 * (len(runs) + 1)), sharex=True)
        axs[0].plot(t, onset_reference(runs[0], ax_i), "k")
        axs[0].set_ylabel("ref HP (m/s²)")
        axs[0].set_title(f"Fig. {fig_no}: onset (high-frequency) specific force along {label}")
        for a, run in zip(axs[1:], runs):
            a.plot(t, onset_reference(run, ax_i), color="0.7", label="reference HP")
            a.plot(t, tangential_cue(run, ax_i), label=f"{run.name}: tangential at head")
            a.set_ylabel("m/s²")
            a.legend(loc="upper right", fontsize=8)
        axs[-1].set_xlabel("t (s)")
        save(fig, f"fig{fig_no}_onset_f{label}.png")
    for fig_no, ax_i, label in ((13, 0, "x"), (14, 1, "y")):
        fig, a = plt.subplots(figsize=(10, 3))
        for run in runs:
            c, v = segmental_error(run.t, tangential_cue(run, ax_i) - onset_reference(run, ax_i))
            a.plot(c, v, "o-", label=run.name)
        a.set_title(f"Fig. {fig_no}: segmental onset error along {label} (RMS per 2 s)")
        a.set_xlabel("t (s)")
        a.set_ylabel("m/s²")
        a.legend()
        save(fig, f"fig{fig_no}_segmental_error_{label}.png")
    for fig_no, (ax_f, ax_ang, name) in ((15, (0, 1, "pitch")), (16, (1, 2, "roll"))):
        fig, axs = plt.subplots(3, 1, figsize=(10, 7), sharex=True)
        axs[0].plot(t, runs[0].col("ref_specific_force_mps2", ax_f), "k", label="reference")
        for run in runs:
            axs[0].plot(run.t, run.col("cab_specific_force_mps2", ax_f), label=f"{run.name} at head")
            axs[1].plot(run.t, run.col("cab_rad", ax_ang) * DEG, label=run.name)
            axs[2].plot(run.t, run.col("cab_rate_radps", ax_ang) * DEG, label=run.name)
        bound = runs[0].params.angle_bounds_rad[ax_ang] * DEG
        for s in (-1, 1):
            axs[1].axhline(s * bound, color="r", lw=0.8, ls="--")
        axs[0].set_ylabel("f (m/s²)")
        axs[1].set_ylabel(f"{name} (deg)")
        axs[2].set_ylabel(f"{name} rate (deg/s)")
        axs[0].set_title(f"Fig. {fig_no}: {'longitudinal' if ax_f == 0 else 'lateral'} motion: specific force, {name} angle and speed")
        for a in axs:
            a.legend(loc="upper right", fontsize=8)
        axs[-1].set_xlabel("t (s)")
        save(fig, f"fig{fig_no}_{'longitudinal' if ax_f == 0 else 'lateral'}.png")
    fig, axs = plt.subplots(2, 1, figsize=(10, 5), sharex=True)
    axs[0].plot(t, runs[0].col("ref_omega_radps", 2) * DEG, "k", label="aircraft r")
    for run in runs:
        axs[0].plot(run.t, run.col("cab_rate_radps", 0) * DEG, label=f"{run.name} yaw speed")
        axs[1].plot(run.t, run.col("cab_rad", 0) * DEG, label=f"{run.name} yaw")
    axs[0].set_ylabel("deg/s")
    axs[1].set_ylabel("deg")
    axs[0].set_title("Fig. 17: yaw speed and yaw angle")
    for a in axs:
        a.legend(loc="upper right", fontsize=8)
    save(fig, "fig17_yaw.png")
    fig, a = plt.subplots(figsize=(10, 3))
    run = runs[-1]
    ind = run.params.yaw_indifference_radps * DEG
    a.plot(run.t, run.col("cab_rate_radps", 0) * DEG, label=f"{run.name} yaw speed")
    for s in (-1, 1):
        a.axhline(s * ind, color="r", lw=0.8, ls="--")
    a.set_title("Fig. 18: yaw speed after the yawing washout (dashed: indifference rate)")
    a.set_ylabel("deg/s")
    a.legend()
    save(fig, "fig18_ywf.png")
    return written
