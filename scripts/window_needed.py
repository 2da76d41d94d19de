"""How long a statistics window must be for the trend table to resolve each comparison: from runs
already made, the difference d of each measure with its 95 % interval half-width w over the window
T (the batch-means intervals inside each run, ``tables.runs``, one run per point); batch means
shrink w as 1/sqrt(T), so the interval excludes zero from about T (w / |d|)^2 on, if d stays what
it is. A rough guide only: with 1-4 batches per run these intervals do not hold their coverage
(``tests/test_coverage.py``), which is why the tables take theirs from replicas. Prints a Markdown table.

    python scripts/window_needed.py results/runs/res_a3_*.nc
"""
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "workflow", "scripts"))
import ncread  # noqa: E402
import tables  # noqa: E402


def main(paths):
    df = tables.runs(paths)
    det = tables.trend_details(df)
    T = float(df.stats_t_star.min())
    print(f"cases: {', '.join(df.case)}; window {T:g}/gamma_w; tau_int {', '.join(f'{t:.2f}' for t in df.tau_int)}; "
          f"batches {', '.join(str(int(n)) for n in df.n_batches)}\n")
    det["half_width"] = 0.5 * (det.hi - det.lo)
    det["window_needed"] = T * (det.half_width / det.difference.abs()) ** 2
    keep = ["comparison", "measure", "kind", "difference", "lo", "hi", "verdict", "window_needed"]
    print(ncread.markdown(det[keep], floatfmt="{:.3g}"))


if __name__ == "__main__":
    main(sys.argv[1:])
