"""The SymPy derivation of the cascade model and the discrete ring (run: ``make derive``)."""
