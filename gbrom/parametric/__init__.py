"""The parametric model over (ω, Λ): training (offline), per-point data, model files and adaptation."""
