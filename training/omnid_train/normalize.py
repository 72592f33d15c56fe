"""Min-max normalization to [-1, 1], as Diffusion Policy's SingleFieldLinearNormalizer ('limits').

y = x * scale + offset with scale = 2 / (max - min), offset = -1 - scale * min; a dimension whose
range max - min is below 1e-4 gets scale = 1, offset = -min (it maps to 0 at its constant value).
"""
import numpy as np
import torch

RANGE_EPS = 1e-4


def stats(x: np.ndarray) -> dict:
    x = np.asarray(x, dtype=np.float64).reshape(-1, x.shape[-1])
    return {"min": x.min(axis=0).astype(np.float32).tolist(),
            "max": x.max(axis=0).astype(np.float32).tolist()}


def scale_offset(st: dict):
    lo = torch.tensor(st["min"], dtype=torch.float32)
    hi = torch.tensor(st["max"], dtype=torch.float32)
    rng = hi - lo
    small = rng < RANGE_EPS
    scale = torch.where(small, torch.ones_like(rng), 2.0 / torch.where(small, torch.ones_like(rng), rng))
    offset = torch.where(small, -lo, -1.0 - scale * lo)
    return scale, offset
