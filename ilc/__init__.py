"""Iterative learning control of an inertia wheel inverted pendulum.

The plant is a C-source FMI 2.0 FMU (``fmu/``); this package drives it
through fmpy (the ILC master), designs stabilising loops and checks the
learning laws' convergence conditions with python-control.
"""

__version__ = "0.1.0"
