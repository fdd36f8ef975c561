"""The seed's showcase (section 3): a collagen-fibril cross-section relaxing in five NaCl
solutions (Table 1), its strain-energy-ratio curves (Fig. 2) and snapshots (Fig. 1).

Table 1 is in the seed's units; the cases are built in CGS: 1 MPa = 1e7 dyn/cm^2,
1 mPa s = 0.01 g/(cm s). The disk: r = 0.2 cm about (1/2, 1/2) in a 1 cm periodic box,
nu = 0.27.
"""

from __future__ import annotations

from dataclasses import dataclass

from fsi import config as cfg

MPA = 1e7  # dyn/cm^2
MPA_S = 0.01  # g/(cm s) per mPa s


@dataclass(frozen=True)
class Solution:
    case: str
    molar: float  # NaCl concentration (M)
    density: float  # g/cm^3
    viscosity_mpas: float  # mPa s
    modulus_mpa: float  # the fibril's E (MPa)


TABLE1 = (
    Solution("I", 0.00, 0.9969, 0.8911, 2.138),
    Solution("II", 0.25, 1.0071, 0.9111, 1.938),
    Solution("III", 0.50, 1.0166, 0.9309, 2.486),
    Solution("IV", 0.75, 1.0261, 0.9512, 3.005),
    Solution("V", 1.00, 1.0349, 0.9722, 4.762),
)

# The defaults: n = 128 resolves the 0.2 cm fibril with 51 cells across and keeps the whole
# study within minutes; 1 ms holds several oscillations. --quick: n = 64 for 0.3 ms.
# The solid mesh: uniform at h/2 (markers at h/2, so fluid cannot pass between them), the
# factorised tangent reused. A mesh graded inwards is 2-3x cheaper (to h or 3/4 h; it keeps
# the smooth ellipse variant's E/E0 within 1e-3), but with the seed's state it moves E/E0 at
# 0.28 ms by 0.006-0.028 (cases I, IV, V at n = 128; measured): the README's table.
DEFAULT = {"fluid": {"n": 128}, "time": {"t_end": 1e-3}}
QUICK = {"fluid": {"n": 64}, "time": {"t_end": 0.3e-3},
         "output": {"snapshot_times": [0.0, 0.07e-3, 0.14e-3, 0.28e-3]}}


def _cgs(value, unit):
    """Unit conversion without binary noise (4.762 MPa is 47620000, not 47619999.99999999)."""
    return float(f"{value * unit:.12g}")


def case_data(sol: Solution, quick: bool = False) -> dict:
    """The case of one row of Table 1 as case-file data (overrides apply on top)."""
    base = QUICK if quick else DEFAULT
    data = {
        "name": sol.case,
        "fluid": {"length": 1.0, "density": sol.density, "viscosity": _cgs(sol.viscosity_mpas, MPA_S)},
        "solid": {"kind": "fe", "shape": "disk", "centre": [0.5, 0.5], "radius": 0.2,
                  "material": "neo-hookean", "E": _cgs(sol.modulus_mpa, MPA), "nu": 0.27, "initial": "seed",
                  "compression": 0.1, "spacing": 0.5, "interior_spacing": 0.0, "reuse_jacobian": True},
        "ib": {}, "time": {}, "output": {},
    }
    for section, values in base.items():
        data[section].update(values)
    return data


def cases(quick: bool = False, overrides=()) -> list[cfg.Case]:
    """The five validated cases (all checked before any is run)."""
    return [cfg.case_from_dict(cfg.apply_overrides(case_data(s, quick), overrides)) for s in TABLE1]


# --compare-schemes: the seed's collocated scheme with its kernel, and the staggered (MAC) scheme
# with the C^2 composite B-spline kernel (issue 6; the README's measurements: of the composite
# kernels cbs54 keeps the least drift and, unlike cbs43, stays stable at the larger time steps).
SCHEMES = {"collocated": "peskin4", "staggered": "cbs54"}


def scheme_cases(quick: bool = False, overrides=()) -> dict[str, list[cfg.Case]]:
    """The five cases on each scheme of :data:`SCHEMES` (the scheme and its kernel set after the
    overrides, so that the two sets differ in those only), all validated before any is run."""
    sets = {}
    for scheme, kernel in SCHEMES.items():
        over = list(overrides) + [f"fluid.scheme={scheme}", f"ib.kernel={kernel}"]
        sets[scheme] = cases(quick, over)
    return sets
