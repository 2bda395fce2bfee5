"""Models (the oracle): regressors of the science field with predictive uncertainty.

The registry maps a name to a ``"module:Class"`` entry point, so listing names imports
nothing heavy (no torch, no gpytorch); `rover_sim.registry` resolves them.
"""

from models.base import Model, ModelError

#: Built-in model plugins: name -> ("module:attribute", one line for `rover-sim list`).
BUILTINS: dict[str, tuple[str, str]] = {
    "gp": (
        "models.gp:GPModel",
        "exact GP (GPyTorch): constant mean, scaled ARD RBF kernel, Adam-fit hyperparameters, refit every step",
    ),
    "bnn": (
        "models.bnn:BNNModel",
        "MC-dropout MLP 2-50-50-50-1, sigmoid, dropout 0.01, 10,000 warm-started Adam steps per sample",
    ),
}

__all__ = ["BUILTINS", "Model", "ModelError"]
