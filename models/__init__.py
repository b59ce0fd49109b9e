"""Vehicle, sensor and navigation models (CasADi expressions, written once)."""
