"""Central finite differences: the one independent check of every derivative in the project."""

import numpy as np


def jacobian(fun, x: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """d fun / d x by central differences: shape (*fun(x).shape, *x.shape)."""
    x = np.asarray(x, dtype=float)
    f0 = np.asarray(fun(x))
    out = np.empty(f0.shape + (x.size,))
    for k in range(x.size):
        dx = np.zeros(x.size)
        dx[k] = h
        out[..., k] = (np.asarray(fun(x + dx.reshape(x.shape))) - np.asarray(fun(x - dx.reshape(x.shape)))) / (2 * h)
    return out.reshape(f0.shape + x.shape)


def gradient(fun, x: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """The gradient of a scalar function, shape x.shape."""
    return jacobian(lambda y: np.asarray(fun(y)).reshape(()), x, h)
