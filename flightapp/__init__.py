"""flightapp: two heterogeneous multirotors carrying a slung bar (Pereira, Roque, Dimarogonas)."""

__version__ = "0.1.0"
