"""Figures 2-6 of the seed from the netCDF files (PDF and PNG each):
Fig. 2 centre-plane velocity vectors with the sphere sections, Fig. 3 velocity magnitude and
deformation rate of the same snapshot, Fig. 4 the same for the contracted channels, Fig. 5 the
normal force of one traced contact against time (three comparisons, one ordinate), Fig. 6 the
PDFs of F_n* (shape x geometry grid, one curve per phi, each with its pointwise 95 % batch-means
band, drawn where its lower bound is positive: beyond it a bin's density is not resolved). Which point feeds which panel comes from
the workflow config (``figures:``); a panel whose case is missing says so."""
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import ncread  # noqa: E402
import study  # noqa: E402
from solver.stats import contact_statistics as statistics  # noqa: E402

FN_LABEL = r"$F_n^* = F_n/(\mu\dot\gamma_w a^2)$"


def path_of(point, paths):
    """The result file of a study point among ``paths`` (None if absent)."""
    want = study.case_id(*point)
    for p in paths:
        if ncread.name_of(p) == want:
            return p
    return None


def absent(ax, what):
    ax.text(0.5, 0.5, f"case absent:\n{what}", ha="center", va="center", transform=ax.transAxes, fontsize=8)


def save(fig, stem):
    fig.tight_layout()
    fig.savefig(f"{stem}.pdf")
    fig.savefig(f"{stem}.png", dpi=130)
    plt.close(fig)


def phi_colours(phis):
    """Seed's colours: highest phi blue, then red, then green."""
    return dict(zip(sorted(phis, reverse=True), ("C0", "C3", "C2", "C1", "C4", "C5", "C6")))


# -- Figs. 2-4: centre plane ------------------------------------------------------------------
def plane(ds):
    """Last snapshot of the centre plane in units of gamma_w H (velocity) and gamma_w (rate)."""
    T = float(ds.attrs["steps_per_shear_time"])  # 1/gamma_w in time steps: gamma_w = 1/T
    H = float(ds.attrs["H"])
    s = ds.isel(snapshot=-1)
    u = s["snapshot_velocity"].transpose("vec", "z", "x").values * T / H
    rate = s["snapshot_deformation_rate"].transpose("z", "x").values * T
    return dict(x=ds["x"].values, z=ds["z"].values, u=u, rate=rate, t=float(s["snapshot_t_star"]),
                spheres=s["snapshot_sphere_position"].values, a=float(ds.attrs["a"]), H=H,
                L=float(ds.attrs.get("L", ds["x"].size)), y=float(ds.attrs.get("snapshot_plane_y", H / 2)))


def sphere_sections(ax, p, colour="w"):
    """Circles of radius sqrt(a^2 - (y_c - y)^2) of the spheres that cut the plane (periodic in x)."""
    a, L = p["a"], p["L"]
    for r in p["spheres"]:
        dy = r[1] - p["y"]
        if abs(dy) < a:
            rad = np.sqrt(a * a - dy * dy)
            x0 = r[0] % L
            for shift in (-L, 0.0, L):
                if -rad <= x0 + shift <= L + rad:
                    ax.add_patch(plt.Circle((x0 + shift, r[2]), rad, color=colour, alpha=0.8, lw=0.5))


def has_snapshot(ds):
    return ds.sizes.get("snapshot", 0) > 0 and "snapshot_velocity" in ds


def fig2(path, stem):
    fig, ax = plt.subplots(figsize=(8, 4))
    if path is None:
        absent(ax, "flow_uniform")
    else:
        with ncread.open_case(path) as ds:
            if not has_snapshot(ds):
                absent(ax, f"{ncread.name_of(path)}: no snapshot")
            else:
                p = plane(ds)
                X, Z = np.meshgrid(p["x"], p["z"])
                ax.quiver(X[:, ::2], Z[:, ::2], p["u"][0][:, ::2], p["u"][2][:, ::2], scale_units="xy",
                          angles="xy", width=0.0015)
                sphere_sections(ax, p, colour="0.4")
                ax.set_xlim(0, p["L"])
                ax.set_ylim(0, p["H"])
                ax.set_title(f"{ncread.name_of(path)}, t* = {p['t']:.3g}, centre plane (1 in 2 vectors along x)", fontsize=9)
    ax.set_aspect("equal")
    ax.set_xlabel("x (lattice units)")
    ax.set_ylabel("z (lattice units)")
    save(fig, stem)


def contour_pair(axes, path, label):
    if path is None:
        for ax in axes:
            absent(ax, label)
        return
    with ncread.open_case(path) as ds:
        if not has_snapshot(ds):
            for ax in axes:
                absent(ax, f"{ncread.name_of(path)}: no snapshot")
            return
        p = plane(ds)
        speed = np.sqrt((p["u"] ** 2).sum(axis=0))
        for ax, field, lab in ((axes[0], speed, r"$|u|/(\dot\gamma_w H)$"), (axes[1], p["rate"], r"$\dot\gamma/\dot\gamma_w$")):
            cs = ax.contourf(p["x"], p["z"], field, levels=16, cmap="viridis")
            plt.colorbar(cs, ax=ax, label=lab, shrink=0.8)
            sphere_sections(ax, p)
            ax.set_xlim(0, p["L"])
            ax.set_ylim(0, p["H"])
            ax.set_aspect("equal")
            ax.set_xlabel("x (lattice units)")
            ax.set_ylabel("z (lattice units)")
            ax.set_title(f"{ncread.name_of(path)}, t* = {p['t']:.3g}", fontsize=8)


def fig3(path, stem):
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.2), squeeze=False)
    contour_pair(axes[0], path, "flow_uniform")
    save(fig, stem)


def fig4(paths, stem):
    fig, axes = plt.subplots(max(len(paths), 1), 2, figsize=(11, 3.2 * max(len(paths), 1)), squeeze=False)
    for row, (label, path) in zip(axes, paths):
        contour_pair(row, path, label)
    save(fig, stem)


# -- Fig. 5: one traced contact ---------------------------------------------------------------
def fig5(groups, stem):
    """``groups``: list of (title, [(label, path or None), ...]); one panel each, same ordinate."""
    colours = ("C0", "C3", "C2", "C1")
    fig, axes = plt.subplots(len(groups), 1, figsize=(7, 2.4 * len(groups)), sharex=True, sharey=True, squeeze=False)
    for ax, (title, curves) in zip(axes[:, 0], groups):
        missing = []
        for colour, (label, path) in zip(colours, curves):
            if path is None:
                missing.append(label)
                continue
            with ncread.open_case(path) as ds:
                if "trace_Fn_star" not in ds or ds.sizes.get("trace_contact", 0) == 0:
                    missing.append(f"{label} (no trace)")
                    continue
                t = ds["trace_t_star"].values
                after = t >= ncread.window(ds)[0]  # the window after the spin-up (the start is not the flow's)
                ax.plot(t[after], ds["trace_Fn_star"].isel(trace_contact=0).values[after],
                        lw=0.7, color=colour, label=label)
        if missing and len(missing) == len(curves):
            absent(ax, ", ".join(missing))
        elif ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc="upper right")
        ax.set_title(title + (" (absent: " + ", ".join(missing) + ")" if missing else ""), fontsize=9)
        ax.axhline(0.0, color="k", lw=0.4)
        ax.set_ylabel(r"$F_n^*$")
    axes[-1, 0].set_xlabel(r"$t^* = t\dot\gamma_w$")
    save(fig, stem)


# -- Fig. 6: PDF grid -------------------------------------------------------------------------
def pdf_band(ds):
    """Pointwise 95 % interval (lo, hi) of the PDF from the time blocks, batched as in the summary
    (``solver.stats.contact_statistics.density_band``); None for a file without blocks or with one batch."""
    parts = ncread.block_parts(ds)
    _, _, m, k = ncread.batching(ds)
    if parts is None or k < 2:
        return None
    iv = statistics.density_band(ds["Fn_star_bin_edges"].values.astype(float), parts, m)
    return iv.lo, iv.hi


def fig6(axes_cfg, paths, stem):
    shapes, phis, geoms = axes_cfg["agglomerate"], axes_cfg["phi"], axes_cfg["h_over_H"]
    colours = phi_colours(phis)
    fig, axes = plt.subplots(len(geoms), len(shapes), figsize=(3.3 * len(shapes), 2.6 * len(geoms)),
                             sharex=True, sharey=True, squeeze=False)
    for i, h in enumerate(geoms):
        for j, shape in enumerate(shapes):
            ax = axes[i, j]
            missing = []
            for phi in sorted(phis, reverse=True):
                path = path_of((shape, phi, h), paths)
                if path is None:
                    missing.append(f"phi={phi:g}")
                    continue
                with ncread.open_case(path) as ds:
                    if not ncread.has_contacts(ds):
                        missing.append(f"phi={phi:g} (no contacts)")
                        continue
                    x, dens = ncread.pdf(ds)
                    band = pdf_band(ds)
                keep = dens > 0
                ax.semilogy(x[keep], dens[keep], lw=0.9, color=colours[phi], label=f"phi={phi:g}")
                if band is not None:
                    lo, hi = band
                    ok = keep & np.isfinite(hi) & (lo > 0)  # where the bin's density is resolved
                    ax.fill_between(x, np.where(ok, lo, np.nan), np.where(ok, hi, np.nan), color=colours[phi],
                                    alpha=0.3, lw=0)
            if len(missing) == len(phis):
                absent(ax, ", ".join(missing))
            elif missing:
                ax.text(0.02, 0.02, "absent: " + ", ".join(missing), transform=ax.transAxes, fontsize=6)
            ax.set_title(f"{shape}, h/H={h:g}", fontsize=9)
            if i == len(geoms) - 1:
                ax.set_xlabel(FN_LABEL)
            if j == 0:
                ax.set_ylabel("PDF")
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=6)
    save(fig, stem)


def draw_all(paths, panels, axes_cfg, outdir):
    os.makedirs(outdir, exist_ok=True)
    stem = lambda n: os.path.join(outdir, f"fig{n}")  # noqa: E731
    fig2(path_of(panels["flow_uniform"], paths), stem(2))
    fig3(path_of(panels["flow_uniform"], paths), stem(3))
    fig4([(f"h/H={p[2]:g}", path_of(p, paths)) for p in panels["flow_contracted"]], stem(4))
    groups = [
        ("quadruplets, uniform channel, by phi", [(f"phi={p[1]:g}", path_of(p, paths)) for p in panels["fig5_phi"]]),
        ("by channel geometry", [(f"h/H={p[2]:g}", path_of(p, paths)) for p in panels["fig5_geometry"]]),
        ("by agglomerate shape", [(p[0], path_of(p, paths)) for p in panels["fig5_shape"]]),
    ]
    fig5(groups, stem(5))
    fig6(axes_cfg, paths, stem(6))


smk = globals().get("snakemake")  # set when Snakemake runs this as a script:
if smk is not None:
    sys.stderr = open(smk.log[0], "w")
    draw_all(list(smk.input), smk.params.panels, smk.params.study,
             os.path.dirname(smk.output.fig2_pdf))
