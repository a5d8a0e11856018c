"""Latency histograms and the statistics file the nodes write at exit."""
from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any


class Hist:
    """Histogram of durations (10 us bins up to 1 s) for p50/p99 without storing samples."""

    BIN = 1e-5

    def __init__(self) -> None:
        self.counts = [0] * 100_001
        self.n = 0
        self.max = 0.0

    def add(self, seconds: float) -> None:
        i = int(seconds / self.BIN)
        self.counts[i if 0 <= i < 100_000 else (100_000 if i > 0 else 0)] += 1
        self.n += 1
        if seconds > self.max:
            self.max = seconds

    def percentile(self, p: float) -> float:
        if not self.n:
            return float("nan")
        need, acc = p / 100.0 * self.n, 0
        for i, c in enumerate(self.counts):
            acc += c
            if acc >= need:
                return (i + 0.5) * self.BIN
        return self.max

    def summary_ms(self) -> dict[str, float]:
        return {"n": self.n, "p50_ms": self.percentile(50) * 1e3,
                "p99_ms": self.percentile(99) * 1e3, "max_ms": self.max * 1e3}


def write_json(path: str, data: Mapping[str, Any]) -> None:
    if path:
        tmp = Path(path + ".tmp")
        tmp.write_text(json.dumps(data, indent=1, default=float))
        os.replace(tmp, path)
