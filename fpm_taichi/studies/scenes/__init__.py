"""Preset scenes: each module builds a :class:`~fpm_taichi.flow.scene.Scene` and knows its
exact or theoretical answer."""
