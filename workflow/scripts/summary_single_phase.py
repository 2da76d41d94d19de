"""Table of the single-phase runs: bulk velocity and wall force per case, from their netCDF."""
import sys

import pandas as pd
import xarray as xr


def main(inputs, output):
    rows = []
    for path in inputs:
        with xr.open_dataset(path) as ds:
            f0, mu, H = ds.attrs["f0"], ds.attrs["mu"], ds.attrs["H"]
            last = ds.isel(time=-1)
            rows.append(dict(
                case=path.rsplit("/", 1)[-1].removesuffix(".nc"), h_over_H=ds.attrs["h_over_H"],
                contraction=ds.attrs["contraction"], H=H, L=ds.attrs["L"], nu=ds.attrs["nu"],
                t_star_end=float(last.t_star), u_bulk=float(last.u_bulk),
                u_bulk_over_f0H2_mu=float(last.u_bulk) * mu / (f0 * H ** 2),
                wall_force_over_body_force=float(last.wall_force.sel(vec="x")) / (f0 * ds.attrs["fluid_nodes"]),
                peak_mach=float(ds.mach_max.max()), mlups=ds.attrs["mlups"], status=ds.attrs["status"],
            ))
    pd.DataFrame(rows).to_csv(output, index=False, float_format="%.6g")


smk = globals().get("snakemake")  # set when Snakemake runs this as a script:
if smk is not None:
    sys.stderr = open(smk.log[0], "w")
    main(list(smk.input), smk.output[0])
