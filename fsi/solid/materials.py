"""Hyperelastic materials as UFL strain energies psi(F) (seed section 2.2).

A material is one function: ``psi(F)`` of the 3x3 deformation gradient (in 2D the
solver embeds the in-plane F with F33 = 1: plane strain). Stress and tangent are
derived from it by UFL (``ufl.variable``/``diff``/``derivative``) in the solver; no
material writes a stress by hand. A user's own energy:

    Material(psi=lambda F: ..., name="mine")      # or subclass and define psi
"""

import functools
import math

import numpy as np
import ufl

from fsi.errors import ConfigError


def _check(name, value, ok, rule):
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ConfigError(f"material parameter {name} = {value!r} is invalid: need a number ({rule}), "
                          f"got {type(value).__name__}")
    if not (math.isfinite(value) and ok(value)):
        raise ConfigError(f"material parameter {name} = {value!r} is invalid: need {rule}")
    return float(value)


def elastic_moduli(E=None, nu=None, mu=None, kappa=None, where="material"):
    """(mu, kappa) from exactly one of the pairs (E, nu) or (mu, kappa), validated.

    mu = E / (2 (1 + nu)), kappa = E / (3 (1 - 2 nu)).
    """
    given_e = E is not None or nu is not None
    given_m = mu is not None or kappa is not None
    if given_e == given_m or (given_e and (E is None or nu is None)) or (
            given_m and (mu is None or kappa is None)):
        raise ConfigError(f"{where}: give either (E, nu) or (mu, kappa); got E={E!r}, nu={nu!r}, "
                          f"mu={mu!r}, kappa={kappa!r}")
    if given_e:
        E = _check("E", E, lambda v: v > 0, "E > 0")
        nu = _check("nu", nu, lambda v: -1 < v < 0.5, "-1 < nu < 0.5")
        return E / (2 * (1 + nu)), E / (3 * (1 - 2 * nu))
    return (_check("mu", mu, lambda v: v > 0, "mu > 0"),
            _check("kappa", kappa, lambda v: v > 0, "kappa > 0"))


def invariants(F):
    """J, C and the isochoric first invariant Ibar1 = tr C / J^(2/3) of a 3x3 F."""
    J = ufl.det(F)
    C = F.T * F
    return J, C, ufl.tr(C) * J ** (-2.0 / 3.0)


class Material:
    """A hyperelastic material: a strain energy density per reference volume.

    Subclasses define ``psi(self, F)``; or pass ``psi=`` (a function of the 3x3 F).
    ``modulus`` is the stiffness scale of the solver's tolerances; by default (None) the
    solver takes psi's shear stiffness at F = I (d^2 psi / dF_01^2: mu for an isotropic
    material). The solver also checks psi there (a scalar, finite with its derivatives) and
    warns when the reference state is not stress-free.
    """

    name = "material"
    modulus = None

    def __init__(self, psi=None, name=None, modulus=None):
        if psi is not None:
            if not callable(psi):
                raise ConfigError(f"Material psi must be a function of F, got {psi!r}")
            self._psi = psi
        elif type(self).psi is Material.psi:
            raise ConfigError("Material needs psi=: a function of the deformation gradient F" if type(self) is Material
                              else f"{type(self).__name__} defines no psi(self, F): a Material subclass defines "
                                   f"psi(self, F), the strain energy of the 3x3 deformation gradient F")
        if name is not None:
            self.name = str(name)
        if modulus is not None:
            self.modulus = _check("modulus", modulus, lambda v: v > 0, "modulus > 0")

    def psi(self, F):
        return self._psi(F)

    def dimension_problem(self, dim):
        """What is wrong with this material in a ``dim``-D solid (None: nothing)."""
        return None

    def __repr__(self):
        return f"{type(self).__name__}({self.name})"


class NeoHookean(Material):
    """The seed's generalised Neo-Hookean: psi = mu/2 (Ibar1 - 3) + kappa/2 (J - 1)^2."""

    name = "neo-hookean"

    def __init__(self, E=None, nu=None, mu=None, kappa=None):
        self.mu, self.kappa = elastic_moduli(E, nu, mu, kappa, "NeoHookean")
        super().__init__(modulus=self.mu)

    def psi(self, F):
        J, _, I1bar = invariants(F)
        return self.mu / 2 * (I1bar - 3) + self.kappa / 2 * (J - 1) ** 2


class SaintVenantKirchhoff(Material):
    """psi = lambda/2 (tr E)^2 + mu tr(E^2), E = (C - I)/2, lambda = kappa - 2 mu / 3."""

    name = "saint-venant-kirchhoff"

    def __init__(self, E=None, nu=None, mu=None, kappa=None):
        self.mu, self.kappa = elastic_moduli(E, nu, mu, kappa, "SaintVenantKirchhoff")
        self.lmbda = self.kappa - 2 * self.mu / 3
        super().__init__(modulus=self.mu)

    def psi(self, F):
        Es = (F.T * F - ufl.Identity(3)) / 2
        return self.lmbda / 2 * ufl.tr(Es) ** 2 + self.mu * ufl.inner(Es, Es)


class MooneyRivlin(Material):
    """Compressible Mooney-Rivlin: c10 (Ibar1 - 3) + c01 (Ibar2 - 3) + kappa/2 (J - 1)^2.

    Ibar2 = I2 / J^(4/3), I2 = (I1^2 - tr C^2)/2. Small-strain shear modulus
    mu = 2 (c10 + c01); from (E, nu) the split is c01 = c01_fraction * mu / 2.
    """

    name = "mooney-rivlin"

    def __init__(self, c10=None, c01=None, kappa=None, E=None, nu=None, c01_fraction=0.25):
        if E is not None or nu is not None:
            if c10 is not None or c01 is not None:
                raise ConfigError("MooneyRivlin: give (c10, c01, kappa) or (E, nu), not both")
            f = _check("c01_fraction", c01_fraction, lambda v: 0 <= v < 1, "0 <= c01_fraction < 1")
            mu, self.kappa = elastic_moduli(E=E, nu=nu, where="MooneyRivlin")
            self.c10, self.c01 = (1 - f) * mu / 2, f * mu / 2
        else:
            if c10 is None or c01 is None or kappa is None:
                raise ConfigError(f"MooneyRivlin: need c10, c01, kappa; got c10={c10!r}, "
                                  f"c01={c01!r}, kappa={kappa!r}")
            self.c10 = _check("c10", c10, lambda v: v >= 0, "c10 >= 0")
            self.c01 = _check("c01", c01, lambda v: v >= 0, "c01 >= 0")
            self.kappa = _check("kappa", kappa, lambda v: v > 0, "kappa > 0")
            if self.c10 + self.c01 <= 0:
                raise ConfigError(f"MooneyRivlin: need c10 + c01 > 0; got {c10!r} + {c01!r}")
        self.mu = 2 * (self.c10 + self.c01)
        super().__init__(modulus=self.mu)

    def psi(self, F):
        J, C, I1bar = invariants(F)
        I2 = (ufl.tr(C) ** 2 - ufl.tr(C * C)) / 2
        I2bar = I2 * J ** (-4.0 / 3.0)
        return (self.c10 * (I1bar - 3) + self.c01 * (I2bar - 3)
                + self.kappa / 2 * (J - 1) ** 2)


class HolzapfelGasserOgden(Material):
    """Neo-Hookean matrix plus exponential collagen fibres (Holzapfel, Gasser, Ogden 2006).

    psi = mu/2 (Ibar1 - 3) + kappa/2 (J - 1)^2 + k1/(2 k2) sum_i [exp(k2 <E_i>^2) - 1],
    E_i = d (I1 - 3) + (1 - 3 d)(I4_i - 1), I4_i = a_i . C a_i, with unit reference fibre
    directions a_i (3-vectors; 2-vectors are in the x1-x2 plane), dispersion d in [0, 1/3],
    and <x> = max(x, 0) when ``tension_only`` (fibres do not bear compression; the energy
    stays C1 there).

    The fibre term takes the full invariants I1 = tr C and I4: with a compressible matrix (the
    seed's nu = 0.27) their isochoric parts J^(-2/3) I would put tension in a fibre that is not
    stretched (a squeeze across it: Ibar4 = J^(-2/3) > 1) or even shortened (Nolan et al. 2014).
    ``isochoric = True`` takes Ibar1, Ibar4 there instead: the 2006 model as written, for a
    nearly incompressible matrix.
    """

    name = "holzapfel-gasser-ogden"

    def __init__(self, k1, k2, fibres, E=None, nu=None, mu=None, kappa=None, dispersion=0.0,
                 tension_only=True, isochoric=False):
        self.mu, self.kappa = elastic_moduli(E, nu, mu, kappa, "HolzapfelGasserOgden")
        self.k1 = _check("k1", k1, lambda v: v >= 0, "k1 >= 0")
        self.k2 = _check("k2", k2, lambda v: v > 0, "k2 > 0")
        self.dispersion = _check("dispersion", dispersion, lambda v: 0 <= v <= 1 / 3,
                                 "0 <= dispersion <= 1/3")
        try:
            a = np.atleast_2d(np.asarray(fibres, dtype=float))
        except (TypeError, ValueError):  # ragged, or not numbers
            a = np.zeros((0, 0))
        for key, flag in (("tension_only", tension_only), ("isochoric", isochoric)):
            if not isinstance(flag, (bool, np.bool_)):
                raise ConfigError(f"HolzapfelGasserOgden {key} = {flag!r}: true or false is required")
        if a.ndim != 2 or a.size == 0 or a.shape[1] not in (2, 3) or not np.all(np.isfinite(a)) or np.any(
                np.linalg.norm(a, axis=1) == 0):
            raise ConfigError(f"HolzapfelGasserOgden fibres must be nonzero 2- or 3-vectors, all of one length, "
                              f"got {fibres!r}")
        self._components = a.shape[1]
        a = np.hstack([a, np.zeros((a.shape[0], 3 - a.shape[1]))])
        self.fibres = a / np.linalg.norm(a, axis=1, keepdims=True)
        self.tension_only = bool(tension_only)
        self.isochoric = bool(isochoric)
        super().__init__(modulus=self.mu)

    def dimension_problem(self, dim):
        """2-vectors in 3D would lie in the x1-x2 plane, across a fibre segment's axis: said, not
        guessed."""
        if dim == 3 and self._components == 2:
            return ("the fibres of a 3D solid need 3 components, e.g. fibres = [[0, 0, 1]] along x3 (2-vectors "
                    "would lie in the x1-x2 plane)")
        return None

    def fibre_modulus(self, dim):
        """The fibres' small-strain tensile modulus at their stiffest direction n (in-plane in 2D),
        which the auto dt adds to solid.E (fsi.runner.solid_stiffness). A uniaxial strain eps
        along n makes E_i = 2 eps c_i, c_i = d + (1 - 3d)(a_i.n)^2 (isochoric: (1 - 3d)((a_i.n)^2
        - 1/3), Ibar1 - 3 being second order), so psi_f = k1/2 sum_i E_i^2 has modulus 4 k1
        sum_i c_i^2: 4 k1 (1 - 2d)^2 for one family along n (isochoric: (16/9) k1 (1 - 3d)^2).
        With tension_only a family counts in the half-wave that stretches it: the larger of the
        sums over c_i > 0 and c_i < 0."""
        if dim == 2:
            t = np.linspace(0.0, np.pi, 1441)
            n = np.stack([np.cos(t), np.sin(t), np.zeros_like(t)], axis=1)
        else:  # a Fibonacci lattice on the sphere
            k = np.arange(20000) + 0.5
            z, phi = 1 - 2 * k / len(k), np.pi * (1 + 5**0.5) * k
            n = np.stack([np.sqrt(1 - z**2) * np.cos(phi), np.sqrt(1 - z**2) * np.sin(phi), z], axis=1)
        d = self.dispersion
        c = (1 - 3 * d) * ((n @ self.fibres.T) ** 2 - 1 / 3) if self.isochoric else (
            d + (1 - 3 * d) * (n @ self.fibres.T) ** 2)
        stretched, squeezed = (np.where(c > 0, c, 0) ** 2).sum(axis=1), (np.where(c < 0, c, 0) ** 2).sum(axis=1)
        both = np.maximum(stretched, squeezed) if self.tension_only else stretched + squeezed
        return float(4 * self.k1 * both.max())

    def psi(self, F):
        J, C, I1bar = invariants(F)
        d = self.dispersion
        psi = self.mu / 2 * (I1bar - 3) + self.kappa / 2 * (J - 1) ** 2
        scale = J ** (-2.0 / 3.0) if self.isochoric else 1.0
        for a in self.fibres:
            a = ufl.as_vector([float(c) for c in a])
            Ei = d * (scale * ufl.tr(C) - 3) + (1 - 3 * d) * (scale * ufl.inner(a, C * a) - 1)
            if self.tension_only:
                Ei = ufl.conditional(ufl.gt(Ei, 0), Ei, 0)
            psi = psi + self.k1 / (2 * self.k2) * (ufl.exp(self.k2 * Ei ** 2) - 1)
        return psi


MATERIALS = {cls.name: cls for cls in
             (NeoHookean, SaintVenantKirchhoff, MooneyRivlin, HolzapfelGasserOgden)}


def as_material(obj, params=None, where="material", own=None):
    """A Material from any way one is given: a Material as it is; a Material subclass made with
    those of ``params`` (the case's E and nu) it takes; a function psi(F) wrapped in a Material
    named after it; "file.py:name", one of these in a file of the user's; or a built-in's name.
    ``own`` (solid.params): keyword arguments of the user's own, for a subclass's __init__ or
    the function's psi(F, ...)."""
    import inspect

    from fsi import user_code

    from fsi.config import params_problem

    params, own = params or {}, own or {}
    problem = params_problem(own)
    if problem:
        raise ConfigError(f"solid.params = {own}: {problem}")
    if isinstance(obj, str) and not user_code.is_reference(obj):
        return make_material(obj, own=own, **params)
    if isinstance(obj, str):
        where = f"{where} = {obj!r}"
        obj, name = user_code.load(obj, where), obj.rpartition(":")[2]
    else:
        name = getattr(obj, "__name__", repr(obj))
    if isinstance(obj, Material):
        if own:
            raise ConfigError(f"solid.params = {own}: {where}: {name} is a Material already made; parameters go to "
                              f"a function psi(F, ...) or a Material subclass")
        return obj
    if isinstance(obj, type) and issubclass(obj, Material):
        # With those of the case's E and nu it takes, as the built-ins take both.
        sig = inspect.signature(obj).parameters
        anything = any(p.kind is p.VAR_KEYWORD for p in sig.values())
        given = {k: v for k, v in params.items() if anything or k in sig} | own
        try:
            return obj(**given)
        except ConfigError as e:
            raise ConfigError(f"{where}: {e}") from None
        except Exception as e:  # the user's own code: whatever it raised, one line
            hint = (" (a Material subclass is made with those of the case's E and nu that its __init__ takes, "
                    "by those names, and solid.params; give any other parameter a default, or a value in "
                    "solid.params)" if isinstance(e, TypeError) else "")
            raise ConfigError(f"{where}: {name}(**{given}) failed: {type(e).__name__}: {e}{hint}") from None
    if callable(obj) and not isinstance(obj, type):
        if own:
            try:
                inspect.signature(obj).bind(None, **own)
            except TypeError as e:
                raise ConfigError(f"solid.params = {own}: {where}: {name}(F, ...) does not take them ({e})") from None
            except ValueError:  # no signature to check (a builtin): the call will say
                pass
            return Material(psi=functools.partial(obj, **own), name=name)
        return Material(psi=obj, name=name)
    raise ConfigError(f"{where}: {name} is {type(obj).__name__}, not a function psi(F), a Material, a Material "
                      f"subclass, \"file.py:name\" naming one, or a built-in's name")


def make_material(name, own=None, **params):
    """A material by name (as in a case file): ``make_material("neo-hookean", E=.., nu=..)``,
    ``own`` (solid.params) the built-in's other parameters (fsi.config.MATERIALS names them);
    or a user's own, ``"path/file.py:attribute"`` (a function psi(F), a Material, or a Material
    subclass, made with ``params`` and ``own``)."""
    from fsi.config import params_problem
    from fsi.user_code import is_reference

    if is_reference(name):
        return as_material(name, params, "solid.material", own=own)
    key = str(name).strip().lower().replace("_", "-").replace(" ", "-")
    if key not in MATERIALS:
        hint = ('; your own is "file.py:name" (the file, a colon, the name of its psi or Material; no spaces)'
                if ".py" in str(name) else "")
        raise ConfigError(f"unknown material {name!r}; known: {', '.join(sorted(MATERIALS))}{hint}")
    own = own or {}
    problem = params_problem(own, key, given=params)
    if problem:
        raise ConfigError(f"solid.params = {own}: {problem}")
    try:
        return MATERIALS[key](**params, **own)
    except ConfigError as e:
        raise ConfigError(f"solid.params = {own}: solid.material = {key!r}: {e}" if own else str(e)) from None
    except TypeError as e:
        raise ConfigError(f"material {name!r}: bad parameters {sorted(params | own)}: {e}") from None
