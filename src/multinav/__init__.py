"""multinav: learned multi-vehicle navigation (MPC expert, attention GNN, closed-loop evaluation)."""

__version__ = "0.1.0"
