"""Table of the particle-laden runs: statistics of the normal contact force F_n* per case (tensile
positive, samples after the spin-up), collisions and overlap, from their netCDF."""
import sys

import numpy as np
import pandas as pd
import xarray as xr


def case_row(path):
    with xr.open_dataset(path) as ds:
        spinup = float(ds.attrs["case.time.spinup"])
        fn = ds.Fn_star.where(ds.t_star >= spinup, drop=True).values.ravel()
        fn = fn[np.isfinite(fn)]
        q = np.percentile(fn, [1, 50, 99]) if fn.size else [np.nan] * 3
        return dict(
            case=path.rsplit("/", 1)[-1].removesuffix(".nc"), agglomerate=ds.attrs["case.agglomerate"],
            phi=float(ds.attrs["case.phi"]), phi_achieved=float(ds.attrs["phi_achieved"]),
            h_over_H=float(ds.attrs["h_over_H"]), n_agglomerates=int(ds.attrs["n_agglomerates"]),
            contacts=int(ds.sizes["contact"]), samples=int(fn.size),
            Fn_mean=float(fn.mean()) if fn.size else np.nan, Fn_std=float(fn.std()) if fn.size else np.nan,
            Fn_p01=q[0], Fn_p50=q[1], Fn_p99=q[2],
            Fn_max_tensile=float(fn.max()) if fn.size else np.nan,
            Fn_max_compressive=float(-fn.min()) if fn.size else np.nan,
            tensile_share=float((fn > 0).mean()) if fn.size else np.nan,
            collisions=int(ds.collisions[-1]), max_overlap_over_a=float(ds.max_overlap_over_a.max()),
            status=ds.attrs["status"],
        )


def main(inputs, output):
    pd.DataFrame([case_row(p) for p in inputs]).to_csv(output, index=False, float_format="%.6g")


if "snakemake" in globals():
    sys.stderr = open(snakemake.log[0], "w")
    main(list(snakemake.input), snakemake.output[0])
