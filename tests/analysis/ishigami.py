"""Ishigami's test function with its known Sobol indices (a = 7, b = 0.1), for the global-sensitivity tests.

A module of its own so that Dask worker processes can import the task by name.
"""
import numpy as np

PROBLEM = {"num_vars": 3, "names": ["x1", "x2", "x3"], "bounds": [[-np.pi, np.pi]] * 3}
S1 = {"x1": 0.3139, "x2": 0.4424, "x3": 0.0}
ST = {"x1": 0.5576, "x2": 0.4424, "x3": 0.2437}


def task(item: dict) -> dict:
    """y = sin x1 + a sin² x2 + b x3⁴ sin x1 at item["x"]."""
    x = item["x"]
    x1, x2, x3 = x["x1"], x["x2"], x["x3"]
    return {"y": float(np.sin(x1) + 7.0 * np.sin(x2) ** 2 + 0.1 * x3**4 * np.sin(x1))}


def item(row: np.ndarray) -> dict:
    """The item of one sampled row."""
    return {"x": {name: float(v) for name, v in zip(PROBLEM["names"], row)}}
