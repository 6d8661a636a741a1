"""mudeca.association: chi-square gating and nearest-neighbour plot-to-track assignment."""
