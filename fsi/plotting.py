"""Figures, drawn from a run's saved output (series.csv, snapshot_*.npz), never in the loop.

Matplotlib with the Agg backend; nothing here imports a solver.
"""

from __future__ import annotations

import re
import tomllib
import zipfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.tri as mtri  # noqa: E402
import numpy as np  # noqa: E402

from fsi.errors import FsiError  # noqa: E402
from fsi.io import read_series  # noqa: E402

DYN_PER_MPA = 1e7


def load_snapshots(case_dir) -> list[dict]:
    """A case's snapshots (snapshot_NNN.npz: not a user's own, nor one still being written)."""
    snaps = []
    for f in sorted(Path(case_dir).glob("snapshot_*.npz")):
        if not re.fullmatch(r"snapshot_\d{3,}\.npz", f.name):
            continue
        try:
            with np.load(f) as z:
                snaps.append({k: z[k] for k in z.files})
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
            raise FsiError(f"{f} cannot be read ({e})") from None
    return snaps


def nearest_snapshot(snaps, t):
    return min(snaps, key=lambda s: abs(float(s["t"]) - t)) if snaps else None


def _box_length(case_dir) -> float:
    f = Path(case_dir) / "case.toml"
    return tomllib.loads(f.read_text())["fluid"]["length"] if f.exists() else 1.0


def draw_state(ax, snap, length, vmax_stress=None, vmax_speed=None, zoom=None):
    """The fluid's speed (filled contours, cm/s) under the solid's von Mises stress (MPa) on its
    deformed mesh (or the membrane's curve). Returns the two mappables for colour bars."""
    n = snap["speed"].shape[0]
    x = np.arange(n) * length / n
    levels = np.linspace(0, vmax_speed or float(snap["speed"].max()) or 1.0, 12)
    cs = ax.contourf(x, x, snap["speed"].T, levels=levels, cmap="Blues", extend="max")
    tpc = None
    if "triangles" in snap:
        tri = mtri.Triangulation(snap["points"][:, 0], snap["points"][:, 1], snap["triangles"])
        tpc = ax.tripcolor(tri, facecolors=snap["von_mises"] / DYN_PER_MPA, cmap="inferno",
                           vmin=0, vmax=vmax_stress)
    else:
        m = snap["markers"]
        ax.plot(np.append(m[:, 0], m[0, 0]), np.append(m[:, 1], m[0, 1]), "k-", lw=1)
    ax.set_aspect("equal")
    if zoom:
        ax.set_xlim(*zoom)
        ax.set_ylim(*zoom)
    ax.set_title(f"t = {float(snap['t']) * 1e3:.2f} ms", fontsize=9)
    ax.set_xlabel("x (cm)", fontsize=7)
    ax.tick_params(labelsize=7)
    return tpc, cs


def _scale(snaps, key, factor=1.0, q=99.0):
    """A shared colour-bar top: the q-th percentile, so the seed's four stress peaks (its
    displacement jumps) do not wash out the rest of the field."""
    vals = [np.percentile(s[key], q) / factor for s in snaps if s is not None and key in s]
    return max(vals) if vals else None


def _colour_bars(fig, tpc, cs, caxes=(None, None), **where):
    if tpc is not None:
        cb = fig.colorbar(tpc, cax=caxes[0], extend="max", **where)
        cb.set_label("solid: von Mises stress (MPa)", fontsize=8)
        cb.ax.tick_params(labelsize=8)
    cb = fig.colorbar(cs, cax=caxes[1], **where)
    cb.set_label("fluid: speed (cm/s)", fontsize=8)
    cb.ax.tick_params(labelsize=8)


def draw_collagen_study(outdir) -> list[Path]:
    """fig2_energy_ratio.png and fig1_snapshots.png in ``outdir``, from its case folders; returns
    the figures drawn (Fig. 1 needs case III's snapshots). A figure not drawn is removed, so an
    earlier study's never passes for this one's."""
    from fsi.studies.collagen import TABLE1

    out = Path(outdir)
    present = [s for s in TABLE1 if (out / s.case / "series.csv").exists()]
    if not present:
        raise FsiError(f"no case output (I..V/series.csv) under {out}")
    drawn = [out / "fig2_energy_ratio.png"]
    (out / "fig1_snapshots.png").unlink(missing_ok=True)
    zoom = (0.2, 0.8)

    # Fig. 2: E(t)/E(0) for the five solutions, with the stress of cases I and V at 0.28 ms.
    fig = plt.figure(figsize=(13, 5.5))
    gs = fig.add_gridspec(2, 4, width_ratios=[2.4, 1, 0.05, 0.05], wspace=0.35, hspace=0.4)
    ax = fig.add_subplot(gs[:, 0])
    for s in present:
        d = read_series(out / s.case / "series.csv")
        ax.plot(d["t"] * 1e3, d["energy_ratio"], label=f"{s.case}: {s.molar:.2f} M NaCl, E = {s.modulus_mpa} MPa")
    ax.axvline(0.28, color="0.6", ls=":", lw=1)
    ax.set_xlabel("t (ms)")
    ax.set_ylabel("strain energy ratio E(t)/E(0)")
    ax.set_title("Collagen fibril in NaCl solutions (seed Fig. 2)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    insets = [(name, nearest_snapshot(load_snapshots(out / name), 0.28e-3)) for name in ("I", "V")]
    shown = [sn for _, sn in insets]
    vmax, smax = _scale(shown, "von_mises", DYN_PER_MPA), _scale(shown, "speed", q=100)
    tpc = cs = None
    for k, (name, snap) in enumerate(insets):
        axi = fig.add_subplot(gs[k, 1])
        if snap is None:
            axi.set_axis_off()
            continue
        tpc, cs = draw_state(axi, snap, _box_length(out / name), vmax_stress=vmax, vmax_speed=smax, zoom=zoom)
        axi.set_title(f"case {name}, t = {float(snap['t']) * 1e3:.2f} ms", fontsize=9)
    if cs is not None:
        _colour_bars(fig, tpc, cs, caxes=(fig.add_subplot(gs[:, 2]), fig.add_subplot(gs[:, 3])))
    fig.savefig(out / "fig2_energy_ratio.png", dpi=120)
    plt.close(fig)

    # Fig. 1: case III (0.50 M) at its snapshot times.
    snaps = load_snapshots(out / "III")
    if snaps:
        k = len(snaps)
        # Constrained layout sizes the colour bars' room by their labels: beside a single panel,
        # with a fixed pad, the two bars' labels overlapped.
        fig, axes = plt.subplots(1, k, figsize=(2.8 * k + 1.8, 3.4), squeeze=False, layout="constrained")
        vmax, smax = _scale(snaps, "von_mises", DYN_PER_MPA), _scale(snaps, "speed", q=100)
        length = _box_length(out / "III")
        for axi, snap in zip(axes[0], snaps):
            tpc, cs = draw_state(axi, snap, length, vmax_stress=vmax, vmax_speed=smax, zoom=zoom)
        _colour_bars(fig, tpc, cs, ax=axes[0].tolist(), shrink=0.9)
        fig.suptitle("Case III (0.50 M NaCl): solid stress and fluid speed contours (seed Fig. 1)", fontsize=10)
        fig.savefig(out / "fig1_snapshots.png", dpi=120, bbox_inches="tight")
        plt.close(fig)
        drawn.append(out / "fig1_snapshots.png")
    return drawn


SCHEME_TITLES = {"collocated": "collocated grid", "staggered": "staggered (MAC) grid"}


def draw_compare_schemes(outdir):
    """fig2_compare_schemes.png in ``outdir``: Fig. 2 (E(t)/E(0) of the five solutions) for each
    scheme side by side (from ``outdir/<scheme>/<case>``), and below it each scheme's area drift:
    the leak the collocated scheme lets through and the staggered one does not."""
    from fsi.studies.collagen import SCHEMES, TABLE1

    out = Path(outdir)
    schemes = [s for s in SCHEMES if any((out / s / c.case / "series.csv").exists() for c in TABLE1)]
    if not schemes:
        raise FsiError(f"no case output ({'|'.join(SCHEMES)}/I..V/series.csv) under {out}")
    fig, axes = plt.subplots(2, len(schemes), figsize=(6.2 * len(schemes), 7.5), squeeze=False,
                             sharex=True, gridspec_kw={"height_ratios": [1.6, 1], "hspace": 0.12})
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for j, scheme in enumerate(schemes):
        top, bottom = axes[0, j], axes[1, j]
        kernel = _case_value(out / scheme, "ib", "kernel") or SCHEMES[scheme]
        t_max = 0.0
        for k, s in enumerate(TABLE1):
            f = out / scheme / s.case / "series.csv"
            if not f.exists():
                continue
            d = read_series(f)
            t_max = max(t_max, float(d["t"][-1]))
            label = f"{s.case}: {s.molar:.2f} M NaCl, E = {s.modulus_mpa} MPa"
            top.plot(d["t"] * 1e3, d["energy_ratio"], color=colours[k], label=label)
            bottom.plot(d["t"] * 1e3, d["area_drift"] * 100, color=colours[k], label=label)
        top.set_title(f"{SCHEME_TITLES.get(scheme, scheme)}, kernel {kernel}", fontsize=11)
        top.set_ylabel("strain energy ratio E(t)/E(0)")
        bottom.set_ylabel("area drift (A(t) - A(0)) / A(0)  (%)")
        bottom.set_title("area drift (each panel its own scale)", fontsize=9)
        bottom.set_xlabel("t (ms)")
        for ax in (top, bottom):
            if t_max >= 0.28e-3:  # the time of the seed's Fig. 2 insets
                ax.axvline(0.28, color="0.6", ls=":", lw=1)
            ax.grid(alpha=0.3)
        bottom.axhline(0.0, color="k", lw=0.6)
        bottom.ticklabel_format(axis="y", style="plain", useOffset=False)
        top.legend(fontsize=8, loc="lower left")
    lo = min(ax.get_ylim()[0] for ax in axes[0])
    for ax in axes[0]:  # the energy curves on one scale, so the two schemes compare by eye
        ax.set_ylim(min(lo, 0.0), 1.02)
    fig.suptitle("Collagen fibril in NaCl solutions (seed Fig. 2): collocated vs staggered scheme", fontsize=12)
    fig.savefig(out / "fig2_compare_schemes.png", dpi=120, bbox_inches="tight")
    plt.close(fig)


def draw_cases_study(outdir, names, labels=None) -> tuple[Path, list[str]]:
    """fig_energy_ratio.png in ``outdir`` for a study of one's own (fsi.studies.sweep): E(t)/E(0)
    of each case, and below it each case's area drift; returns it and the cases with no output.
    ``names`` are folders under ``outdir`` ("." for one run's own), ``labels`` their legend's."""
    labels = dict(zip(names, labels or names))
    out = Path(outdir)
    present = [n for n in names if (out / n / "series.csv").exists()]
    if not present:
        raise FsiError(f"no case output ({', '.join(n + '/series.csv' for n in names)}) under {out}")
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 7.5), sharex=True,
                                      gridspec_kw={"height_ratios": [1.6, 1], "hspace": 0.12})
    for name in present:
        d = read_series(out / name / "series.csv")
        top.plot(d["t"] * 1e3, d["energy_ratio"], label=labels[name])
        bottom.plot(d["t"] * 1e3, d["area_drift"] * 100, label=labels[name])
    top.set_ylabel("strain energy ratio E(t)/E(0)")
    # The series' area column is a volume in 3D.
    dims = {_own_case_value(out / n, "fluid", "dim") or 2 for n in present}
    what = {frozenset({2}): "area drift (A(t) - A(0)) / A(0)", frozenset({3}): "volume drift (V(t) - V(0)) / V(0)"}
    bottom.set_ylabel(what.get(frozenset(dims), "area (3D: volume) drift") + "  (%)")
    bottom.set_xlabel("t (ms)")
    for ax in (top, bottom):
        ax.grid(alpha=0.3)
    bottom.axhline(0.0, color="k", lw=0.6)
    bottom.ticklabel_format(axis="y", style="plain", useOffset=False)
    top.legend(fontsize=8)
    missing = [n for n in names if n not in present]
    title = (f"{len(present)} of {len(names)} cases" if missing else f"{len(present)} cases" if len(present) > 1
             else f"case {labels[present[0]]}")
    top.set_title(f"{title}, {out.name}", fontsize=11)
    path = out / "fig_energy_ratio.png"
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return path, missing


def _case_value(folder, section, key):
    """``section.key`` of the first case.toml under ``folder`` (None if none)."""
    for f in sorted(Path(folder).glob("*/case.toml")):
        return tomllib.loads(f.read_text()).get(section, {}).get(key)
    return None


def _own_case_value(folder, section, key):
    """``section.key`` of ``folder``'s own case.toml (None if none, or unreadable: only a label)."""
    try:
        return tomllib.loads((Path(folder) / "case.toml").read_text()).get(section, {}).get(key)
    except (OSError, ValueError):
        return None
