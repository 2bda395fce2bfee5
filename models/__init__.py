"""Models (the oracle): regressors of the science field with predictive uncertainty.

The registry maps a name to a ``"module:Class"`` entry point, so listing names imports
nothing heavy (no torch, no gpytorch); `rover_sim.registry` resolves them.

Importing this package puts the numerical mode's settings in the environment before any
model imports torch (`models.numerics`): the same seed gives the same numbers on every
x86-64 machine.
"""

from models import numerics as _numerics

_numerics.configure()

from models.base import Model, ModelError  # noqa: E402 - after the numerical mode is set

#: Built-in model plugins: name -> ("module:attribute", one line for `rover-sim list`,
#: how figures show it: {"colour": ...}).
BUILTINS: dict[str, tuple[str, str, dict[str, object]]] = {
    "gp": (
        "models.gp:GPModel",
        "exact GP (GPyTorch): constant mean, scaled ARD RBF kernel, L-BFGS-fit hyperparameters, refit every step",
        {"colour": "#1f77b4"},
    ),
    "bnn": (
        "models.bnn:BNNModel",
        "MC-dropout MLP 2-50-50-50-1, sigmoid, dropout 0.01, 10,000 warm-started Adam steps per sample",
        {"colour": "#d62728"},
    ),
}

__all__ = ["BUILTINS", "Model", "ModelError"]
