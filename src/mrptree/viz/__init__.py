"""Figures (matplotlib). The only subpackage that imports a plotting library."""
