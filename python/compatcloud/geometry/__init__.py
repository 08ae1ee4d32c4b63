"""Clouds and their geometry: the :class:`~compatcloud.geometry.cloud.Cloud`, the
domains, the generators, the interior samplers, boundary quadratures and surfaces."""
