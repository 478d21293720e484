"""The PDF of ``diffsim identify``: fit of the predicted against the measured poses, the
normalized residuals, the model check (residual autocorrelations and the cross-correlation
with the commands, within their calibrated bands, and every test's verdict), and the 95 %
confidence ellipse of wheel radius and base diameter."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np


def write_identify_pdf(path: Path, result: dict[str, Any], dt: float) -> None:
    """Write the identification report to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.backends.backend_pdf import PdfPages

    with PdfPages(path) as pdf:
        for i, (exp, tr) in enumerate(zip(result["experiments"], result["traces"], strict=True)):
            name = result["logs"][i]
            t = np.arange(len(exp)) * dt
            meas, pred = exp[:, 4:7], tr["predicted"]
            fig = plt.figure(figsize=(11, 8.5))
            gs = fig.add_gridspec(3, 2, width_ratios=(1.2, 1))
            ax = fig.add_subplot(gs[:, 0])
            ax.plot(meas[:, 0], meas[:, 1], ".", ms=2, color="0.6", label="measured")
            ax.plot(pred[:, 0], pred[:, 1], "-", lw=1.2, color="C0", label="model, one step ahead")
            ax.set_aspect("equal", adjustable="datalim")
            ax.set_xlabel("x [m]")
            ax.set_ylabel("y [m]")
            ax.legend(loc="best", fontsize=8)
            ax.set_title(f"{name}: predicted against measured poses", fontsize=10)
            for j, lab in enumerate(("x [m]", "y [m]", "theta [rad]")):
                a = fig.add_subplot(gs[j, 1])
                a.plot(t, meas[:, j], ".", ms=2, color="0.6", label="measured")
                a.plot(t, pred[:, j], "-", lw=1, color="C0", label="predicted")
                a.set_ylabel(lab)
                if j == 0:
                    a.legend(
                        loc="upper left",
                        fontsize=7,
                        bbox_to_anchor=(0, 1.25),
                        ncol=2,
                        frameon=False,
                    )
            a.set_xlabel("t [s]")
            fig.subplots_adjust(left=0.07, right=0.98, bottom=0.07, top=0.93, wspace=0.25)
            pdf.savefig(fig)
            plt.close(fig)

            fig, axes = plt.subplots(4, 1, figsize=(11, 8.5), sharex=True)
            z = tr["innovation"] / tr["innovation_std"]
            for j, lab in enumerate(("x", "y", "theta")):
                # Only the measured ticks have an innovation (NaN elsewhere).
                ok = np.isfinite(z[:, j])
                axes[j].plot(t[ok], z[ok, j], lw=0.6, color="C1")
                axes[j].axhline(1.96, ls=":", color="k", lw=0.6)
                axes[j].axhline(-1.96, ls=":", color="k", lw=0.6)
                axes[j].set_ylabel(f"{lab} innovation / std")
            enc = exp[1:, 2:4] - tr["motor"][:-1]
            axes[3].plot(t[1:], enc[:, 0], lw=0.6, label="right")
            axes[3].plot(t[1:], enc[:, 1], lw=0.6, label="left")
            axes[3].set_ylabel("encoder - model [rad/s]")
            axes[3].set_xlabel("t [s]")
            axes[3].legend(loc="upper right", fontsize=7)
            fig.suptitle(
                f"{name}: residuals (normalized innovations should stay within +-1.96 about 95 % "
                f"of the time; rms {result['residual_rms']:.2f})",
                fontsize=10,
            )
            fig.subplots_adjust(left=0.08, right=0.98, bottom=0.07, top=0.93, hspace=0.15)
            pdf.savefig(fig)
            plt.close(fig)

        if "model_check" in result:
            _check_page(pdf, plt, result["model_check"])

        fig, ax = plt.subplots(figsize=(8.5, 8.5))
        names = result["params"]
        est = result["estimates"]
        if "robot.wheel_radius" in names and "robot.base_diameter" in names:
            i, j = names.index("robot.wheel_radius"), names.index("robot.base_diameter")
            # The core's covariance (the Fisher inverse without its null space).
            full = np.array(
                [[np.nan if x is None else x for x in row] for row in result["covariance"]]
            )
            cov = full[np.ix_([i, j], [i, j])]
            ok = bool(np.all(np.isfinite(cov)))
            if ok:
                vals, vecs = np.linalg.eigh(cov)
                ok = bool(np.all(vals > 0))
            c = np.array([result["values"][i], result["values"][j]])
            if ok:
                k = np.sqrt(5.991)  # chi-square, 2 dof, 95 %
                a = np.linspace(0, 2 * np.pi, 200)
                pts = c[:, None] + vecs @ (
                    k * np.sqrt(vals)[:, None] * np.vstack([np.cos(a), np.sin(a)])
                )
                ax.plot(pts[0], pts[1], color="C0", label="95 % confidence region")
                ax.set_title("wheel radius and base diameter: estimate and 95 % ellipse (Fisher)")
            else:
                ax.set_title("wheel radius and base diameter: the information is rank-deficient")
            ax.plot(*c, "o", color="C3", label="estimate")
            ax.set_xlabel("wheel radius [m]")
            ax.set_ylabel("base diameter [m]")
            ax.ticklabel_format(useOffset=False)
            ax.legend(loc="best")
        else:
            ax.axis("off")
        lines = [
            f"{n}: {e['value']:.6g}"
            + (
                f" +- {e['std']:.2g} (95 %: {e['ci95'][0]:.6g} .. {e['ci95'][1]:.6g})"
                if e["std"] is not None
                else " (not identifiable)"
            )
            for n, e in est.items()
        ]
        lines.append(f"loss {result['loss']:.4f} per measurement")
        if result.get("validation_loss") is not None:
            lines.append(f"validation loss {result['validation_loss']:.4f}")
        lines += [f"warning: {w}" for w in result["warnings"]]
        fig.text(0.02, 0.01, "\n".join(lines), fontsize=7, family="monospace", va="bottom")
        fig.subplots_adjust(bottom=0.25)
        pdf.savefig(fig)
        plt.close(fig)


def _check_page(pdf: Any, plt: Any, mc: dict[str, Any]) -> None:
    """The model check: the correlations against their bands, and each test's verdict."""
    c = mc["correlations"]
    fig, axes = plt.subplots(4, 1, figsize=(11, 8.5), height_ratios=(1, 1, 1, 1.3))
    panels = (
        ("encoder_acf", "encoder_band", 0, "wheel-speed error autocorrelation"),
        ("pose_acf", "pose_band", 0, "pose innovation autocorrelation"),
        ("command_xcorr", "command_band", 1, "wheel-speed error vs earlier command increment"),
    )
    for ax, (key, band, first, title) in zip(axes, panels, strict=False):
        rho = np.asarray(c[key], dtype=float)
        lags = np.arange(first, first + len(rho))
        b = np.asarray([np.nan if v is None else v for v in c[band]], dtype=float)
        ax.bar(lags, rho, width=0.6, color="C0")
        ok = np.isfinite(b)
        ax.fill_between(lags[ok], -b[ok], b[ok], color="0.85", step="mid", zorder=0)
        ax.axhline(0, color="k", lw=0.5)
        ax.set_ylabel("correlation", fontsize=8)
        ax.set_title(f"{title} (grey: 99 % of the fitted model's own)", fontsize=9)
        ax.set_xticks(lags)
    axes[2].set_xlabel("lag [ticks]")
    axes[3].axis("off")
    lines = []
    for name, t in mc["tests"].items():
        band = (
            f"[{t['lower']:.4g}, {t['threshold']:.4g}]"
            if "lower" in t
            else f"<= {t['threshold']:.4g}"
        )
        lines.append(
            f"{'pass' if t['pass'] else 'FAIL'}  {name:<28} {t['statistic']:>10.4g}  {band}"
        )
    cal = (
        f"thresholds from {mc['replicates']} closed-loop simulations of the fitted model"
        if mc["replicates"]
        else f"textbook thresholds ({mc['note']})"
    )
    head = (
        f"model check: {'the model fits the logs' if mc['model_fits'] else 'the model does NOT fit'}"
        f" ({cal}; {100 * mc['level']:g} % false alarms over the whole check)"
    )
    if mc.get("warning"):
        head += "\n" + "\n".join(_wrap(mc["warning"], 130))
    axes[3].text(
        0.0, 1.0, head + "\n\n" + "\n".join(lines), fontsize=7, family="monospace", va="top"
    )
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.03, top=0.95, hspace=0.55)
    pdf.savefig(fig)
    plt.close(fig)


def _wrap(text: str, width: int) -> list[str]:
    import textwrap

    return textwrap.wrap(text, width)
