"""The Lai-Peskin immersed-boundary time step (seed section 2.3; DESIGN.md "the method").

    X^n --interp v^n--> X^{n+1/2} --structure--> F^{n+1/2} --spread (-F)--> f^{n+1/2}
        --fluid substeps--> v^{n+1/2}, v^{n+1} --interp v^{n+1/2} at X^{n+1/2}--> X^{n+1}

This module is the loop and nothing else: it knows the fluid, the bridge and a structure
(any object with ``reference_positions``, ``forces(X)`` and ``energy()``), never their insides.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fsi.errors import InstabilityError
from fsi.fluid.fft import empty_block
from fsi.fluid.navier_stokes import NonFiniteInput, _positive
from fsi.ib import Markers, sampling


def _distributed(fluid) -> bool:
    """True for a slab-distributed fluid (fsi.fluid.distributed.DistributedNavierStokes)."""
    return hasattr(fluid, "local_box") and hasattr(fluid, "comm")


@dataclass
class StepReport:
    """What one step did: the power each side saw (equal and opposite: Newton's third law)."""

    power_structure: float  # sum_a F_a . U_a at n+1/2: rate of work of the fluid on the structure
    power_fluid: float  # sum_x f . v^{n+1/2} h^d: rate of work of the structure on the fluid
    dissipation: float  # viscous dissipation rate at n+1/2
    kinetic: float  # kinetic energy of v^{n+1/2}
    max_speed: float  # max |v^{n+1/2}|
    v_half: np.ndarray  # v^{n+1/2} (the fluid's buffer: copy to keep)


class CoupledSolver:
    """Carries (v, X, t) through Lai-Peskin steps. ``v`` and ``X`` are owned copies.

    With a :class:`~fsi.fluid.distributed.DistributedNavierStokes` the loop runs distributed:
    ``v`` (and ``v0``) is this rank's slab, the bridge is :class:`fsi.ib.distributed.DistributedMarkers`
    (markers and forces replicated, so X is the same on every rank), the power of the fluid and
    the max speed are reduced over the ranks. Otherwise, the serial NavierStokes and Markers.
    """

    def __init__(self, fluid, structure, kernel: str, v0=None, X0=None, t0: float = 0.0, step0: int = 0,
                 sample_spacing: float | None = None):
        self.fluid = fluid
        self.grid = fluid.grid
        self.structure = structure
        self.kernel = kernel
        # The bridge reads and writes each velocity component where the fluid keeps it.
        self.layout = "staggered" if fluid.scheme == "staggered" else "collocated"
        self.comm = fluid.comm if _distributed(fluid) else None
        if self.comm is not None:
            from fsi.ib.distributed import DistributedMarkers

            make = lambda X: DistributedMarkers(fluid, X, kernel=kernel, layout=self.layout)  # noqa: E731
            shape = fluid.local_vector_shape
        else:
            make = lambda X: Markers(self.grid, X, kernel=kernel, layout=self.layout)  # noqa: E731
            shape = self.grid.vector_shape
        # A structure with facets (``structure.facets``) gets bridge points on those longer than
        # sample_spacing (fsi.ib.sampling); the others, and every facet when it is None, none.
        facets = getattr(structure, "facets", None)
        if sample_spacing is not None and (isinstance(sample_spacing, bool) or not (
                isinstance(sample_spacing, (int, float, np.number)) and sample_spacing > 0)):
            raise ValueError(f"sample_spacing must be a positive number (or None, or inf: no "
                             f"sampling), got {sample_spacing!r}")
        self._bridge = lambda X: sampling.bridge(make, X, facets, sample_spacing)
        self.v = np.zeros(shape) if v0 is None else np.array(v0, dtype=float)
        if self.v.shape != shape:
            raise ValueError(f"v0 has shape {self.v.shape}, expected {shape}")
        reference = np.asarray(structure.reference_positions)
        self.X = np.array(reference if X0 is None else X0, dtype=float)
        if self.X.shape != reference.shape or not np.all(np.isfinite(self.X)):
            raise ValueError(f"X0 must be finite marker positions shaped as the structure's reference_positions "
                             f"{reference.shape}, got shape {self.X.shape}"
                             + ("" if self.X.shape != reference.shape else " with non-finite entries"))
        if not np.all(np.isfinite(self.v)):
            raise ValueError("v0 has non-finite entries")
        make(self.X)  # the kernel and the layout checked now, not at the first step
        self.X_half = self.X
        self._f, = empty_block([shape])  # the force density, reused every step (huge pages:
        self._f[...] = 0.0                # the fluid's stencil passes read it twice a step)
        self.t = float(t0)
        if not np.isfinite(self.t) or isinstance(step0, bool) or not isinstance(step0, (int, np.integer)) or step0 < 0:
            raise ValueError(f"t0 must be finite and step0 a count, got t0 = {t0!r}, step0 = {step0!r}")
        self.step_index = int(step0)

    def step(self, dt: float, check=None) -> StepReport:
        """One step. ``check(report)``, if given, runs before the new state is committed: if it
        raises, (v, X, t) stay at step n. A bad ``dt`` raises ValueError before anything moves."""
        dt = _positive("dt", dt)
        ns = self.fluid
        # Substep 1 for the markers: X^{n+1/2} = X^n + dt/2 U(v^n, X^n).
        U_n = self._bridge(self.X).interpolate(self.v)
        X_half = self.X + 0.5 * dt * U_n
        # The structure at X^{n+1/2}: one solve serves both fluid substeps.
        F = self.structure.forces(X_half)
        markers_half = self._bridge(X_half)
        with np.errstate(over="ignore", invalid="ignore"):  # an overflow: the fluid's check below names it
            f = markers_half.spread(F, out=self._f)  # = -sum_a F_a delta_h(x - X_a)
        try:
            v_half, v_new = ns.step(self.v, f, dt)
        except NonFiniteInput as e:  # v is finite (the run's checks): the forces overflowed
            raise InstabilityError(f"the force density spread from the boundary forces is not finite "
                                   f"(max |F| = {np.max(np.abs(F)):.3e}; the fluid says: {e})") from e
        # Substep 2 for the markers: X^{n+1} = X^n + dt U(v^{n+1/2}, X^{n+1/2}).
        U_half = markers_half.interpolate(v_half)
        # Overflow here is caught by the run's check, which names the step: no numpy warning first.
        with np.errstate(over="ignore", invalid="ignore"):
            power_fluid, kinetic, dissipation, max_speed = ns.energetics(v_half, f)  # global, all ranks
            power_structure = float(np.sum(F * U_half))
        report = StepReport(
            power_structure=power_structure,
            power_fluid=power_fluid,
            dissipation=dissipation,
            kinetic=kinetic,
            max_speed=max_speed,
            v_half=v_half,
        )
        self.X_half = X_half
        if check is not None:
            check(report)
        self.X = self.X + dt * U_half
        np.copyto(self.v, v_new)  # v_new is the fluid's buffer, overwritten next step
        self.t += dt
        self.step_index += 1
        return report
