"""fsi: finite-element immersed-boundary fluid-structure interaction on FEniCSx.

The pieces (each importable on its own, arrows one way):
``fsi.fluid`` (periodic FFT Navier-Stokes), ``fsi.ib`` (delta kernels, markers),
``fsi.solid`` (UFL energies, gmsh meshes, SNES), ``fsi.coupling`` (the time step), ``fsi.runner`` (the loop).
"""

__version__ = "0.1.0"
