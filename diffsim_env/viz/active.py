"""The PDF of ``diffsim active``: the cost (predicted with its posterior band, and true where the
plant is simulated) against the number of experiments, and each parameter's estimate with its
95 % interval per round."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np


def write_active_pdf(path: Path, summary: dict[str, Any]) -> None:
    """Write the loop's report to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.backends.backend_pdf import PdfPages

    rounds = summary["rounds"]
    n = np.array([r["experiments"] for r in rounds])
    with PdfPages(path) as pdf:
        fig, ax = plt.subplots(figsize=(11, 8.5))
        pm = np.array([r["predicted_cost"]["mean"] for r in rounds])
        ax.plot(n, pm, "o-", color="C0", label="predicted (posterior mean)")
        band = [(i, r["predicted_cost"]["ci95"]) for i, r in enumerate(rounds)]
        band = [(i, b) for i, b in band if b is not None]
        if band:
            idx = [i for i, _ in band]
            ax.fill_between(
                n[idx],
                [b[0] for _, b in band],
                [b[1] for _, b in band],
                color="C0",
                alpha=0.2,
                label="predicted, 95 % of posterior robots",
            )
        truth = [(r["experiments"], r["true_cost"]) for r in rounds if r["true_cost"]]
        if truth:
            x = [e for e, _ in truth]
            m = np.array([t["mean"] for _, t in truth])
            lo = m - np.array([t["ci95"][0] for _, t in truth])
            hi = np.array([t["ci95"][1] for _, t in truth]) - m
            ax.errorbar(x, m, yerr=[lo, hi], fmt="s-", color="C3", capsize=3, label="true (plant)")
        ax.set_xlabel("experiments on the plant")
        ax.set_ylabel(summary["metric"])
        ax.set_xticks(n)
        ax.set_title(
            f"diffsim active: deployed controller's cost (criterion {summary['criterion']}; "
            f"round 0 = tuned on the model alone)\n{summary.get('stopped') or ''}",
            fontsize=10,
        )
        ax.legend(loc="best", fontsize=8)
        fig.tight_layout()
        pdf.savefig(fig)
        plt.close(fig)

        fitted = [r for r in rounds if r["estimates"]]
        if fitted:
            names = summary["parameters"]
            cols = 2
            rows = (len(names) + cols - 1) // cols
            fig, axes = plt.subplots(rows, cols, figsize=(11, 8.5), squeeze=False)
            for i, name in enumerate(names):
                a = axes[i // cols][i % cols]
                x = [r["experiments"] for r in fitted]
                v = np.array([r["estimates"][name]["value"] for r in fitted])
                s = np.array(
                    [
                        r["estimates"][name]["std"]
                        if r["estimates"][name]["std"] is not None
                        else np.nan
                        for r in fitted
                    ]
                )
                a.errorbar(x, v, yerr=1.96 * s, fmt="o-", capsize=3, color="C0")
                a.set_title(f"{name} (95 % interval)", fontsize=9)
                a.set_xticks(x)
                a.tick_params(labelsize=8)
            for j in range(len(names), rows * cols):
                axes[j // cols][j % cols].axis("off")
            fig.suptitle("Posterior per round (experiments on the x axis)", fontsize=11)
            fig.tight_layout()
            pdf.savefig(fig)
            plt.close(fig)
