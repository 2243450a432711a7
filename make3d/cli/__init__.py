"""The ``make3d`` command line (click)."""
