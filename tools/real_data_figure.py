"""Knee and hip flexion of a run over the gait cycle, beside approximate normative curves.

    python tools/real_data_figure.py REC OUT [--window 7.25 15] [-o docs/figures/x.png]

REC is the recording (for the foot IMUs: heel strikes from ``fgposer.estimator.gait``), OUT
the ``fgposer run`` output (its ``poses.npz``). Each stride between two strikes of the same
foot inside the window is resampled to 0-100 % of the gait cycle; the figure shows every
stride, their mean, and the normative curve. Prints the per-side ranges of motion and the
number of strides.

The normative curves are approximate: means for adults walking at natural cadence, read by
eye at 5 % steps from the sagittal-plane plots of Winter, *Biomechanics and Motor Control of
Human Movement* (4th ed., 2009, fig. 'joint angles, natural cadence') and Perry & Burnfield,
*Gait Analysis: Normal and Pathological Function* (2nd ed., 2010), which agree to a few
degrees. They show the expected shape and range, not a clinical reference band.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from fgposer.estimator.gait import foot_strikes
from fgposer.recording import load_recording

CYCLE_PCT = np.arange(0, 101, 5)
NORMATIVE_DEG = {  # flexion positive, 0-100 % of the cycle from heel strike, every 5 %
    "knee": [5, 12, 18, 20, 18, 14, 10, 7, 6, 6, 9, 16, 30, 46, 58, 62, 58, 46, 28, 12, 5],
    "hip": [30, 29, 26, 21, 16, 11, 6, 2, -2, -6, -9, -10, -6, 2, 12, 21, 28, 32, 33, 32, 30],
}
FOOT_SENSOR_SEGMENTS = {"l": "l_ankle", "r": "r_ankle"}


def strides(t_s: np.ndarray, angle_deg: np.ndarray, strikes_s: np.ndarray,
            window_s: tuple[float, float]) -> np.ndarray:
    """(S, 101) the angle over each stride between consecutive strikes inside the window."""
    rows = []
    inside = strikes_s[(strikes_s >= window_s[0]) & (strikes_s <= window_s[1])]
    for a, b in zip(inside[:-1], inside[1:], strict=True):
        if not 0.7 <= b - a <= 1.8:  # not one stride (a turn, a pause, a missed strike)
            continue
        u = a + (b - a) * np.linspace(0.0, 1.0, 101)
        rows.append(np.interp(u, t_s, angle_deg))
    return np.array(rows).reshape(-1, 101)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("recording")
    parser.add_argument("run")
    parser.add_argument("--window", type=float, nargs=2, default=(7.25, 15.0), metavar="S")
    parser.add_argument("--smoothed", action="store_true",
                        help="use the fixed-lag smoothed poses instead of the online ones")
    parser.add_argument("-o", "--output", default="docs/figures/real_data_gait.png")
    args = parser.parse_args()

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rec = load_recording(args.recording)
    poses = np.load(Path(args.run) / "poses.npz")
    kind = "smoothed" if args.smoothed else "online"
    t = poses["t_s"]
    q = np.rad2deg(poses[f"joint_angles_{kind}"])
    names = list(poses["dof_names"])
    window = (float(args.window[0]), float(args.window[1]))
    by_segment = {imu.segment: imu for imu in rec.imus.values()}

    fig, axes = plt.subplots(2, 2, figsize=(9, 6), sharex=True)
    pct = np.arange(101)
    for col, side in enumerate(("l", "r")):
        foot = by_segment.get(FOOT_SENSOR_SEGMENTS[side])
        if foot is None:
            raise SystemExit(f"{args.recording}: no IMU on the {side} foot to find heel strikes")
        strikes = foot_strikes(foot)
        for row, joint in enumerate(("hip", "knee")):
            series = q[:, names.index(f"{side}_{joint}_flexion")]
            inside = (t >= window[0]) & (t <= window[1])
            cycles = strides(t, series, strikes, window)
            ax = axes[row, col]
            for c in cycles:
                ax.plot(pct, c, color="tab:blue", alpha=0.25, lw=0.8)
            if len(cycles):
                ax.plot(pct, cycles.mean(axis=0), color="tab:blue", lw=2,
                        label=f"fgposer, {len(cycles)} strides")
            ax.plot(CYCLE_PCT, NORMATIVE_DEG[joint], color="k", ls="--", lw=1.5,
                    label="normative (approx.)")
            ax.set_title(f"{'left' if side == 'l' else 'right'} {joint} flexion")
            ax.set_ylabel("deg")
            ax.grid(alpha=0.3)
            print(f"{side} {joint}: range {np.ptp(series[inside]):.1f} deg over "
                  f"{window[0]:g}-{window[1]:g} s, {len(cycles)} strides, mean stride peak "
                  f"{cycles.max(axis=1).mean() if len(cycles) else float('nan'):.1f} deg")
    for ax in axes[1]:
        ax.set_xlabel("% gait cycle (heel strike to heel strike)")
    axes[0, 0].legend(fontsize=8, loc="upper center")
    fig.suptitle(f"{rec.name}: {kind} estimate, {window[0]:g}-{window[1]:g} s")
    fig.tight_layout()
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
