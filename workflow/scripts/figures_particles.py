"""Figures of the particle-laden runs, from their netCDF: the normal contact force against time
(seed, Fig. 5), its probability density over the statistics period (Fig. 6), and per case the flow
on the centre plane y = W/2 at the last snapshot (Figs. 2-4: speed and deformation rate, with the
sections of the spheres that cut the plane)."""
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import xarray as xr  # noqa: E402


def name_of(path):
    return os.path.basename(path).removesuffix(".nc")


def fn_timeseries(paths, out, max_contacts=6):
    fig, axes = plt.subplots(len(paths), 1, figsize=(7, 2.2 * len(paths)), squeeze=False, sharex=True)
    for ax, path in zip(axes[:, 0], paths):
        with xr.open_dataset(path) as ds:
            for c in range(min(max_contacts, ds.sizes["contact"])):
                ax.plot(ds.t_star, ds.Fn_star[:, c], lw=0.8)
            ax.axvline(float(ds.attrs["case.time.spinup"]), color="0.6", ls=":", lw=0.8)
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_ylabel(r"$F_n^*$")
        ax.set_title(name_of(path), fontsize=9)
    axes[-1, 0].set_xlabel(r"$t^* = t\dot\gamma_w$")
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)


def fn_pdf(paths, out):
    fig, ax = plt.subplots(figsize=(6, 4))
    for path in paths:
        with xr.open_dataset(path) as ds:
            counts = ds.Fn_star_counts.values.astype(float)
            edges = ds.Fn_star_bin_edges.values
            total = counts.sum()
            if total == 0:
                continue
            pdf = counts / (total * np.diff(edges))
            keep = pdf > 0
            ax.semilogy(ds.Fn_star_bin.values[keep], pdf[keep], lw=1, label=name_of(path))
    ax.set_xlabel(r"$F_n^* = F_n/(\mu\dot\gamma_w a^2)$ (tensile > 0)")
    ax.set_ylabel("probability density")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)


def flow(path, out):
    with xr.open_dataset(path) as ds:
        fig, axes = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
        if ds.sizes.get("snapshot", 0) == 0:
            for ax in axes:
                ax.text(0.5, 0.5, "no snapshot in this run (case key sampling.snapshots)", ha="center",
                        transform=ax.transAxes)
        else:
            s = ds.isel(snapshot=-1)
            a, W = float(ds.attrs["a"]), float(ds.attrs["H"])
            speed = np.sqrt((s.snapshot_velocity ** 2).sum("vec"))
            fields = [(speed / float(speed.max()), r"$|u|/|u|_{max}$"),
                      (s.snapshot_deformation_rate / float(ds.attrs["gamma_w"]), r"$\dot\gamma/\dot\gamma_w$")]
            for ax, (field, label) in zip(axes, fields):
                im = ax.pcolormesh(ds.x, ds.z, field, shading="auto", cmap="viridis")
                fig.colorbar(im, ax=ax, label=label)
                for r in s.snapshot_sphere_position.values:
                    dy = r[1] - W / 2
                    if abs(dy) < a:
                        ax.add_patch(plt.Circle((r[0], r[2]), np.sqrt(a * a - dy * dy), fill=False, color="w", lw=0.8))
                ax.set_aspect("equal")
                ax.set_ylabel("z (lattice units)")
            axes[0].set_title(f"{name_of(path)}, t* = {float(s.snapshot_t_star):.2f}, centre plane", fontsize=9)
        axes[-1].set_xlabel("x (lattice units)")
        fig.tight_layout()
        fig.savefig(out, dpi=120)
        plt.close(fig)


if "snakemake" in globals():
    sys.stderr = open(snakemake.log[0], "w")
    inputs = list(snakemake.input)
    fn_timeseries(inputs, snakemake.output.timeseries)
    fn_pdf(inputs, snakemake.output.pdf)
    for path, out in zip(inputs, snakemake.output.flow):
        flow(path, out)
