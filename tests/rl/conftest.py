"""The RL tests need the ``rl`` extra (torch, stable-baselines3); skip them without it."""

import pytest

pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")
