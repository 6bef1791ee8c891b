"""Plain NumPy / Python versions of the ErrP goal inference: the tests' oracle and the benchmark baseline.

Nothing is shared with :mod:`bcijax.policies.errp` beyond the definitions in its docstring.
"""

from __future__ import annotations

import math
from statistics import NormalDist

import numpy as np

MOVES = ((-1, 0), (1, 0), (0, -1), (0, 1))  # UP, DOWN, LEFT, RIGHT; action 4 is GOAL


def value_iteration(n: int, step_reward=-1.0, wrong_goal_reward=-10.0, gamma=1.0, sweeps=None) -> np.ndarray:
    """Q (G, S, 5) by Python loops over goals, states and actions; unavailable moves -inf."""
    S = n * n
    sweeps = 2 * S if sweeps is None else sweeps
    Q = np.full((S, S, 5), -np.inf)
    for goal in range(S):
        V = np.array([0.0 if s == goal else wrong_goal_reward for s in range(S)])
        for _ in range(sweeps):
            new = V.copy()
            for s in range(S):
                r, c = divmod(s, n)
                best = 0.0 if s == goal else wrong_goal_reward
                for dr, dc in MOVES:
                    if 0 <= r + dr < n and 0 <= c + dc < n:
                        best = max(best, step_reward + gamma * V[(r + dr) * n + c + dc])
                new[s] = best
            V = new
        for s in range(S):
            r, c = divmod(s, n)
            for a, (dr, dc) in enumerate(MOVES):
                if 0 <= r + dr < n and 0 <= c + dc < n:
                    Q[goal, s, a] = step_reward + gamma * V[(r + dr) * n + c + dc]
            Q[goal, s, 4] = 0.0 if s == goal else wrong_goal_reward
    return Q


def p_correct(Q: np.ndarray, tau: float) -> np.ndarray:
    """``exp((Q - max Q) / tau)`` per goal and state, 0 where unavailable."""
    best = Q.max(axis=-1, keepdims=True)
    with np.errstate(invalid="ignore"):
        return np.where(np.isfinite(Q), np.exp((Q - best) / tau), 0.0)


def bayes_update(posterior: list[float], p_corr: list[float], decoder_p: float, floor: float) -> list[float]:
    """Eq. 3 with plain Python floats (probabilities, not logs)."""
    weights = [
        prior * max(decoder_p * pc + (1 - decoder_p) * (1 - pc), floor)
        for prior, pc in zip(posterior, p_corr, strict=True)
    ]
    total = sum(weights)
    return [w / total for w in weights]


def online_episode(
    rng: np.random.Generator,
    Q: np.ndarray,
    p_corr: np.ndarray,
    goal: int,
    start: int,
    n: int,
    tpr: float,
    tnr: float,
    conv_p: float = 0.9,
    epsilon: float = 0.1,
    floor: float = 1e-3,
    max_actions: int = 300,
) -> tuple[bool, int, int]:
    """Algorithm 2 with the greedy strategy, one episode in NumPy: (converged, actions, inferred goal)."""
    G = n * n
    log_post = np.full(G, -math.log(G))
    mu_c, mu_e = (NormalDist().inv_cdf(min(rate, 1 - 1e-15)) for rate in (tpr, tnr))
    optimal = Q >= Q.max(axis=-1, keepdims=True) - 1e-6
    state = start
    for t in range(max_actions):
        r, c = divmod(state, n)
        avail = [0 <= r + dr < n and 0 <= c + dc < n for dr, dc in MOVES] + [True]
        if rng.random() < epsilon:
            a = int(rng.choice([i for i in range(5) if avail[i]]))
        else:
            best = int(np.argmax(log_post))
            a = int(rng.choice([i for i in range(5) if avail[i] and optimal[best, state, i]]))
        correct = bool(optimal[goal, state, a])
        z = (mu_c if correct else -mu_e) + rng.normal()
        decoder_p = 1 / (1 + math.exp(-(mu_c + mu_e) * z))
        like = decoder_p * p_corr[:, state, a] + (1 - decoder_p) * (1 - p_corr[:, state, a])
        log_post = log_post + np.log(np.maximum(like, floor))
        log_post -= np.logaddexp.reduce(log_post)
        if a < 4:
            state = (r + MOVES[a][0]) * n + c + MOVES[a][1]
        if math.exp(log_post.max()) >= conv_p:
            return True, t + 1, int(np.argmax(log_post))
    return False, max_actions, int(np.argmax(log_post))
