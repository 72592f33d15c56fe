"""What omnid_train's two trainers share (train.py: experts; gate.py: learned gates): seeding, the
random streams a checkpoint carries, atomic checkpoints, the CSV log (trimmed back to the
checkpoint on resume), the progress bar and the wall-clock limit of one session.

    rngs = Rngs(seed)                       # torch generator (seed + 1) and numpy (seed)
    log = CsvLog(path, header, resume_step)  # None: a fresh log
    session = Session(total=N, start=step, time_limit_min=M, progress=True, desc="rgb")
    for step in session:                     # stops at N (or stop), or when the limit passes
        ...; session.postfix(loss=...)
    session.timed_out
"""
from __future__ import annotations

import csv
import os
import random
import time
from typing import Dict, List, Optional, Sequence

import numpy as np
import torch

CHECKPOINT = "checkpoint.pt"
LOG = "train_log.csv"


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


class Rngs:
    """The run's random streams: `gen` (torch, seed + 1) and `np` (numpy, seed), and the global
    torch and Python states, all saved in a checkpoint and restored on resume."""

    def __init__(self, seed: int):
        self.gen = torch.Generator().manual_seed(seed + 1)
        self.np = np.random.default_rng(seed)

    def state(self) -> dict:
        return {"torch_gen": self.gen.get_state(), "torch_global": torch.get_rng_state(),
                "numpy": self.np.bit_generator.state, "python": random.getstate()}

    def restore(self, d: dict) -> None:
        self.gen.set_state(d["torch_gen"])
        self.np.bit_generator.state = d["numpy"]
        if "torch_global" in d:  # older gate checkpoints kept only the two streams
            torch.set_rng_state(d["torch_global"])
        if "python" in d:
            random.setstate(d["python"])


def save_checkpoint(path: str, payload: dict) -> None:
    """Written beside and renamed over: a kill mid-write leaves the previous checkpoint."""
    tmp = path + ".tmp"
    torch.save(payload, tmp)
    os.replace(tmp, path)


def load_checkpoint(path: str) -> dict:
    return torch.load(path, map_location="cpu")


def trim_log(csv_path: str, last_step: int) -> None:
    """Drops log rows written after the checkpoint being resumed."""
    if not os.path.exists(csv_path):
        return
    with open(csv_path) as f:
        rows = list(csv.reader(f))
    keep = rows[:1] + [r for r in rows[1:] if int(r[0]) <= last_step]
    with open(csv_path, "w", newline="") as f:
        csv.writer(f).writerows(keep)


class CsvLog:
    """train_log.csv: a fresh file (resume_step None) or the old one trimmed to resume_step."""

    def __init__(self, path: str, header: Sequence[str], resume_step: Optional[int]):
        if resume_step is None:
            if os.path.exists(path):
                os.remove(path)
        else:
            trim_log(path, resume_step)
        new = not os.path.exists(path)
        self._f = open(path, "a", newline="")
        self._w = csv.writer(self._f)
        if new:
            self._w.writerow(list(header))

    def row(self, values: Sequence) -> None:
        self._w.writerow(list(values))
        self._f.flush()

    def close(self) -> None:
        self._f.close()


class Session:
    """One session's steps: iterating yields step numbers start+1 .. min(total, stop) and stops
    early (timed_out) once time_limit_min minutes have passed since `since` (default: now)."""

    def __init__(self, total: int, start: int = 0, stop: Optional[int] = None, time_limit_min: float = 0.0,
                 since: Optional[float] = None, progress: bool = False, desc: str = ""):
        self.total, self.step = total, start
        self.stop = min(total, stop) if stop else total
        self.t_start = time.time()
        origin = self.t_start if since is None else since
        self.deadline = origin + time_limit_min * 60 if time_limit_min > 0 else float("inf")
        self.timed_out = False
        self._bar = None
        if progress:
            from tqdm import tqdm
            self._bar = tqdm(total=total, initial=start, desc=desc, dynamic_ncols=True)

    def __iter__(self):
        try:
            while self.step < self.stop:
                if time.time() > self.deadline:
                    self.timed_out = True
                    break
                self.step += 1
                yield self.step
                if self._bar is not None:
                    self._bar.update(1)
        finally:
            if self._bar is not None:
                self._bar.close()

    def postfix(self, **values) -> None:
        if self._bar is not None:
            self._bar.set_postfix(**values)

    def elapsed(self) -> float:
        return time.time() - self.t_start


def window_mean(values: List[float]) -> float:
    return float(np.mean(values)) if values else float("nan")


def restore_args(a, saved: Dict, keep: Sequence[str]) -> None:
    """On resume: every saved argument comes back except those in `keep` (what a later session
    may change: steps, limits, threads, progress, cadence)."""
    for k, v in saved.items():
        if k not in keep and hasattr(a, k):
            setattr(a, k, v)
