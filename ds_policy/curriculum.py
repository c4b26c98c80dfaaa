"""Curriculum on the target direction psi_t (paper, Methods, "Curriculum learning")."""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np

from ds_policy.config import CurriculumConfig


class PsiTCurriculum:
    """Widens the psi_t sampling range when the current stage is mastered.

    Only uniformly sampled episodes count (episodes drawn from the weak-wind or edge share would
    bias the judgement); the window is cleared at every widening.
    """

    def __init__(self, config: CurriculumConfig) -> None:
        self.config = config
        self.low, self.high = config.start_deg
        self.window: deque[bool] = deque(maxlen=config.window)
        self.stage = 0
        self.history: list[dict[str, float]] = []

    @property
    def range_deg(self) -> tuple[float, float]:
        return (self.low, self.high)

    @property
    def finished(self) -> bool:
        return self.low <= self.config.final_deg[0] and self.high >= self.config.final_deg[1]

    def record(self, success: np.ndarray, oversampled: np.ndarray) -> None:
        """Add the outcomes (bool arrays) of episodes that just ended."""
        self.window.extend(bool(s) for s in np.asarray(success)[~np.asarray(oversampled)])

    def success_rate(self) -> float:
        return float(np.mean(self.window)) if self.window else 0.0

    def maybe_widen(self, step: int) -> bool:
        """Widen by ``step_deg`` per side if the window is full and above threshold."""
        c = self.config
        if self.finished or len(self.window) < c.window or self.success_rate() < c.threshold:
            return False
        self.low = max(c.final_deg[0], self.low - c.step_deg)
        self.high = min(c.final_deg[1], self.high + c.step_deg)
        self.stage += 1
        self.history.append({"step": step, "low": self.low, "high": self.high})
        self.window.clear()
        return True

    def state_dict(self) -> dict[str, Any]:
        return {"low": self.low, "high": self.high, "window": list(self.window), "stage": self.stage,
                "history": list(self.history)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.low, self.high, self.stage = state["low"], state["high"], state["stage"]
        self.window = deque(state["window"], maxlen=self.config.window)
        self.history = list(state["history"])
