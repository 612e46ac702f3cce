"""Theory, scene presets and validations: exact and linear-theory answers, the Poisson
verification, the Laplace, Rayleigh-Taylor, rising-bubble, curvature and channel
studies, and the published reference data.  Imports from the engine, io and flow."""
