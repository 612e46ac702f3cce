"""The engine: Taichi runtime, particle fields, cell-list neighbours, the weighted
least-squares core (:mod:`.lsq`), derivative operators, Krylov solvers and the FPM
elliptic solver.  Imports nothing from the other layers."""
