"""Target entropy H*(ρ) (eqs 24–26) and the ρ rule (eq 27)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bgcb_jax.agent.entropy import target_entropy, update_rho

A = 9


def test_target_entropy_values():
    h_max = 9 * np.log(2.0)
    assert float(target_entropy(0.0, A)) == pytest.approx(h_max, rel=1e-6)
    assert float(target_entropy(1.0, A)) == pytest.approx(-9.0, rel=1e-6)
    want = h_max - 0.01 * (h_max + 9.0)
    assert float(target_entropy(0.01, A)) == pytest.approx(want, rel=1e-6)
    assert float(target_entropy(0.01, A)) == pytest.approx(6.0859, abs=1e-3)
    assert float(target_entropy(0.5, 2)) == pytest.approx((2 * np.log(2) - 2) / 2, rel=1e-6)


def _step(rho, c, h, kappa=5):
    return jax.jit(update_rho, static_argnums=3)(rho, c, h, A, 1.1, 0.01, kappa)


def test_rho_moves_when_entropy_reaches_target():
    rho, c = _step(0.5, 2, float(target_entropy(0.5, A)) + 0.005)
    assert float(rho) == pytest.approx(0.55, rel=1e-6) and int(c) == 0
    rho, c = _step(0.5, 2, float(target_entropy(0.5, A)) - 0.009)
    assert float(rho) == pytest.approx(0.55, rel=1e-6) and int(c) == 0


def test_rho_stays_otherwise_and_counts():
    h = float(target_entropy(0.5, A)) + 0.5
    rho, c = _step(0.5, 2, h)
    assert float(rho) == pytest.approx(0.5) and int(c) == 3


def test_rho_forced_after_kappa_updates():
    h = float(target_entropy(0.5, A)) + 3.0  # never close
    rho, c = 0.5, 0
    history = []
    for _ in range(10):
        rho, c = _step(rho, c, h, kappa=5)
        history.append(float(rho))
    assert history[:4] == [0.5] * 4
    assert history[4] == pytest.approx(0.55, rel=1e-6)  # the 5th update forces it
    assert history[5:9] == [history[4]] * 4
    assert history[9] == pytest.approx(0.605, rel=1e-5)


def test_rho_never_passes_one():
    rho, c = _step(0.95, 0, float(target_entropy(0.95, A)))
    assert float(rho) == 1.0
    rho, c = _step(1.0, 0, float(target_entropy(1.0, A)))
    assert float(rho) == 1.0 and int(c) == 0


def test_squashed_entropy_max_is_the_squashed_policys_largest_entropy():
    """SQUASHED_MAX_PER_DIM is the maximum over σ of H(tanh(u)), u ~ N(0, σ²) (quadrature),
    and the policy's own ln π (losses.squashed_gaussian) gives it at that σ (Monte Carlo)."""
    from scipy import optimize

    from bgcb_jax.agent import losses
    from bgcb_jax.agent.entropy import SQUASHED_MAX_PER_DIM

    x, w = np.polynomial.hermite_e.hermegauss(200)
    w = w / w.sum()

    def h(log_s):
        u = np.exp(log_s) * x
        log_det = 2 * (np.log(2) - u - np.logaddexp(0, -2 * u))
        return 0.5 * np.log(2 * np.pi * np.e) + log_s + np.sum(w * log_det)

    best = optimize.minimize_scalar(lambda s: -h(s), bounds=(-3, 2), method="bounded",
                                    options={"xatol": 1e-10})
    assert -best.fun == pytest.approx(SQUASHED_MAX_PER_DIM, abs=1e-6)
    assert -best.fun < np.log(2)
    eps = jax.random.normal(jax.random.PRNGKey(0), (200_000, 1))
    _, logp = losses.squashed_gaussian(jnp.zeros((1,)), jnp.full((1,), best.x), eps)
    assert -float(jnp.mean(logp)) == pytest.approx(SQUASHED_MAX_PER_DIM, abs=5e-3)
    assert float(target_entropy(0.0, A, "squashed")) == pytest.approx(A * SQUASHED_MAX_PER_DIM)
    assert float(target_entropy(1.0, A, "squashed")) == pytest.approx(-A)
