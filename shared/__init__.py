"""slipguard: tactile slip prediction and grip stabilization (Veiga, Peters, Hermans 2018)."""

__version__ = "0.1.0"
