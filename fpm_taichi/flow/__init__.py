"""The two-phase flow solver: scenes and shapes, time-step limits, the interface
(colour, normals, curvature, balanced force), particle management, the projection
step, diagnostics, running and restarting a scene.  Imports from :mod:`..engine` and
:mod:`..io` only."""
