"""Robustness of the lowering to uncertain bridge parameters: the factors, their ranges and why.

ranges: the uncertain factors (`Factor`, `FACTORS`) and the batch items they make (`item_maker`). The
sampling, batches and statistics are `analysis`'s, which samples any object with .name, .low, .high.
"""
from .ranges import FACTORS, KINDS, Factor, FactorError, item_maker

__all__ = ["FACTORS", "KINDS", "Factor", "FactorError", "item_maker"]
