"""Schedules, the forward process, Eqn 5 / Eqn 9 and the network building blocks."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_edp.diffusion import losses, networks
from mjx_edp.diffusion import schedules as sch


@pytest.mark.parametrize("name", sch.SCHEDULES)
@pytest.mark.parametrize("k", [5, 100, 1000])
def test_tables_are_consistent(name, k):
    if name == "linear" and k == 5:
        with pytest.raises(ValueError):  # beta_max = 20 / K > 1
            sch.make_schedule(name, k)
        k = 50
    s = sch.make_schedule(name, k)
    assert s.num_steps == k
    abar = s.alphas_cumprod
    assert np.all(np.diff(abar) < 0) and abar[0] < 1 and abar[-1] > 0
    np.testing.assert_allclose(abar, np.cumprod(1 - s.betas))
    np.testing.assert_allclose(s.sqrt_abar**2 + s.sqrt_one_minus_abar**2, 1.0)
    # Posterior q(a_{k-1} | a_k, a_0) by conditioning the joint Gaussian, derived independently.
    prev = np.concatenate([[1.0], abar[:-1]])
    alpha = 1 - s.betas
    coef2 = np.sqrt(alpha) * (1 - prev) / (1 - abar)
    np.testing.assert_allclose(s.posterior_mean_coef2, coef2, rtol=1e-10)
    np.testing.assert_allclose(
        s.posterior_mean_coef1, np.sqrt(prev) - coef2 * np.sqrt(abar), atol=1e-12
    )
    var = (1 - prev) - alpha * (1 - prev) ** 2 / (1 - abar)
    np.testing.assert_allclose(s.posterior_variance, var, atol=1e-12)


def test_linear_rescales_with_k():
    np.testing.assert_allclose(sch.make_schedule("linear", 1000).betas[[0, -1]], [1e-4, 0.02])
    np.testing.assert_allclose(sch.make_schedule("linear", 100).betas[[0, -1]], [1e-3, 0.2])


def test_cosine_matches_closed_form():
    k = 1000
    s = sch.make_schedule("cosine", k)
    t = np.arange(1, k + 1) / k
    f = lambda t: np.cos((t + 0.008) / 1.008 * np.pi / 2) ** 2  # noqa: E731
    mid = slice(0, 900)  # before beta hits its 0.999 cap
    np.testing.assert_allclose(s.alphas_cumprod[mid], (f(t) / f(0))[mid], rtol=1e-9)
    assert s.betas.max() <= 0.999


def test_vp_total_integral_is_k_independent():
    # abar_K = exp(-int_0^1 beta(t) dt) = exp(-(b_min + (b_max - b_min) / 2)) for every K.
    for k in (5, 50, 1000):
        np.testing.assert_allclose(
            sch.make_schedule("vp", k).alphas_cumprod[-1], np.exp(-(0.1 + 9.9 / 2)), rtol=1e-9
        )


def test_continuous_time_view():
    s = sch.make_schedule("linear", 1000)
    tk = (np.arange(1000) + 1) / 1000
    np.testing.assert_allclose(sch.log_alpha_at(s, tk), 0.5 * np.log(s.alphas_cumprod), atol=1e-12)
    np.testing.assert_allclose(sch.model_time(s, tk), np.arange(1000), atol=1e-9)
    t = np.linspace(1e-3, 1.0, 77)
    np.testing.assert_allclose(sch.t_of_lambda(s, sch.lambda_at(s, t)), t, atol=1e-9)
    assert np.all(np.diff(sch.lambda_at(s, t)) < 0)


@pytest.mark.parametrize("name", sch.SCHEDULES)
def test_action_approximation_inverts_forward_process(name):
    s = sch.make_schedule(name, 1000 if name != "vp" else 5)
    key = jax.random.key(0)
    a0 = jax.random.uniform(key, (512, 6), minval=-0.999, maxval=0.999)
    eps = jax.random.normal(jax.random.key(1), a0.shape)
    k = jax.random.randint(jax.random.key(2), (512,), 0, s.num_steps)
    ak = losses.q_sample(s, a0, k, eps)
    # With the true noise Eqn 9 returns the clean action (up to float32 rounding of 1/sqrt(abar)).
    np.testing.assert_allclose(losses.approximate_action(s, ak, k, eps), a0, atol=2e-3)
    np.testing.assert_allclose(losses.approximate_action(s, ak, k, eps, clip=False), a0, atol=2e-3)
    low = k < s.num_steps // 2 if s.num_steps > 5 else k < 3
    np.testing.assert_allclose(losses.approximate_action(s, ak, k, eps)[low], a0[low], atol=1e-5)
    # ... and with a wrong noise it does not.
    wrong = losses.approximate_action(s, ak, k, eps + 0.5, clip=False)
    assert float(jnp.abs(wrong - a0).min()) > 1e-3
    # The forward process has the right marginal moments at a fixed k.
    kk = jnp.full((200000,), s.num_steps // 2)
    x = losses.q_sample(s, jnp.full((200000, 1), 0.5), kk, jax.random.normal(key, (200000, 1)))
    np.testing.assert_allclose(float(x.mean()), 0.5 * s.sqrt_abar[s.num_steps // 2], atol=5e-3)
    np.testing.assert_allclose(float(x.std()), s.sqrt_one_minus_abar[s.num_steps // 2], rtol=5e-3)


def test_diffusion_loss_is_mse():
    e = jnp.arange(12.0).reshape(3, 4)
    assert float(losses.diffusion_loss(e, e)) == 0.0
    np.testing.assert_allclose(float(losses.diffusion_loss(e, e + 2.0)), 4.0)


def test_mish_matches_reference_and_gradient():
    x = jnp.linspace(-30.0, 30.0, 10001)
    np.testing.assert_allclose(networks.mish(x), jax.nn.mish(x), atol=2e-6, rtol=2e-6)
    g = jax.vmap(jax.grad(networks.mish))(x)
    np.testing.assert_allclose(g, jax.vmap(jax.grad(jax.nn.mish))(x), atol=2e-6, rtol=2e-5)


def test_networks_shapes_and_ensemble_independence():
    obs, act = jnp.ones((7, 17)), jnp.zeros((7, 6))
    net = networks.NoiseNet(act_dim=6)
    p = net.init(jax.random.key(0), obs, act, jnp.zeros(7))
    assert net.apply(p, obs, act, jnp.float32(3.0)).shape == (7, 6)
    # the time embedding matters: different k, different output
    assert float(jnp.abs(net.apply(p, obs, act, 3.0) - net.apply(p, obs, act, 700.0)).max()) > 1e-3
    emb = networks.sinusoidal_embedding(jnp.array([0.0, 5.0]))
    assert emb.shape == (2, 16)
    np.testing.assert_allclose(emb[0], np.r_[np.ones(8), np.zeros(8)])
    np.testing.assert_allclose(emb[1, 8 + 1], np.sin(5.0 * np.exp(-np.log(10000.0) / 8)), rtol=1e-6)
    critic = networks.Critic()
    cp = critic.init(jax.random.key(1), obs, act)
    q = critic(cp, obs, act)
    assert q.shape == (2, 7)
    assert float(jnp.abs(q[0] - q[1]).max()) > 1e-4  # two independent initialisations
    for j in (0, 1):
        np.testing.assert_allclose(
            critic.member(cp, jnp.int32(j), obs, act), q[j], rtol=1e-5, atol=1e-6
        )
    ln = networks.NoiseNet(act_dim=6, layer_norm=True)
    assert "LayerNorm_0" in ln.init(jax.random.key(0), obs, act, jnp.zeros(7))["params"]["MLP_0"]


def test_noise_net_first_layer_is_dense_on_concat():
    obs = jax.random.normal(jax.random.key(0), (5, 17))
    act = jax.random.normal(jax.random.key(1), (5, 6))
    net = networks.NoiseNet(act_dim=6, hidden=(32, 32))
    p = net.init(jax.random.key(2), obs, act, jnp.zeros(5))
    out = net.apply(p, obs, act, jnp.float32(7.0))
    np.testing.assert_allclose(
        out, net.apply(p, obs, act, jnp.full((5,), 7.0)), rtol=1e-5, atol=1e-6
    )
    pp = p["params"]
    temb = networks.TimeEmbedding().apply({"params": pp["TimeEmbedding_0"]}, jnp.full((5,), 7.0))
    h = jnp.concatenate([obs, act, temb], -1) @ pp["kernel_in"] + pp["bias_in"]
    ref = networks.MLP((32,), 6).apply({"params": pp["MLP_0"]}, networks.mish(h))
    np.testing.assert_allclose(out, ref, rtol=1e-5, atol=1e-6)
