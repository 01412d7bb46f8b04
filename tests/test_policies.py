"""Tests of :mod:`policies`: centralized-critic TD3/DDPG policy and the algorithm presets."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3 import DDPG, TD3
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.torch_layers import FlattenExtractor, NatureCNN
from stable_baselines3.common.type_aliases import TrainFrequencyUnit
from torch import nn

from policies import PRESETS, AlgoPreset, CentralCriticTD3Policy, make_model
from policies.central_critic import BatchedLinear, CentralizedCritic, DecentralizedActor
from policies.fast_update import CentralCriticDDPG, CentralCriticTD3

N, L, S, A = 3, 5, 7, 3
OBS_DIM = N * L + S
ACT_DIM = N * A
TINY_ARCH = dict(pi=[16], qf=[32])


class TeamEnv(gym.Env):
    """Synthetic team env with the project's layout: ``[local_0, local_1, local_2, state]``.

    Drone ``i``'s best action is ``tanh`` of the first ``A`` entries of its own local observation,
    so the reward depends on the actions and a decentralized actor can learn it.
    """

    metadata: dict = {"render_modes": []}

    def __init__(self, n_agents: int = N, local_obs_dim: int = L, state_dim: int = S, episode_len: int = 20):
        super().__init__()
        self.n, self.L, self.S, self.episode_len = n_agents, local_obs_dim, state_dim, episode_len
        self.observation_space = spaces.Box(-5.0, 5.0, (n_agents * local_obs_dim + state_dim,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (n_agents * A,), np.float32)
        self._obs = np.zeros(self.observation_space.shape, np.float32)
        self._t = 0

    def _sample(self) -> np.ndarray:
        return self.np_random.normal(size=self.observation_space.shape).clip(-5, 5).astype(np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._t = 0
        self._obs = self._sample()
        return self._obs.copy(), {}

    def step(self, action):
        local = self._obs[: self.n * self.L].reshape(self.n, self.L)
        target = np.tanh(local[:, :A]).reshape(-1)
        reward = -float(np.sum((np.asarray(action, np.float32) - target) ** 2))
        self._t += 1
        self._obs = self._sample()
        return self._obs.copy(), reward, False, self._t >= self.episode_len, {}


def _tiny_model(algo_cls: type[TD3], share_actor_weights: bool = True, seed: int = 0, **kwargs) -> TD3:
    return algo_cls(
        CentralCriticTD3Policy,
        TeamEnv(),
        learning_starts=50,
        batch_size=16,
        buffer_size=1_000,
        seed=seed,
        device="cpu",
        policy_kwargs=dict(n_agents=N, local_obs_dim=L, net_arch=TINY_ARCH, share_actor_weights=share_actor_weights),
        **kwargs,
    )


def _policy(share_actor_weights: bool = True, critic_uses_local_obs: bool = True, n_critics: int = 2):
    th.manual_seed(0)
    env = TeamEnv()
    return CentralCriticTD3Policy(
        env.observation_space,
        env.action_space,
        lambda _: 1e-3,
        n_agents=N,
        local_obs_dim=L,
        share_actor_weights=share_actor_weights,
        critic_uses_local_obs=critic_uses_local_obs,
        net_arch=TINY_ARCH,
        n_critics=n_critics,
    )


def _slices() -> list[tuple[str, slice]]:
    """(name, index range) of every block of the observation: each drone's local slice, then the state."""
    out = [(f"local_{j}", slice(j * L, (j + 1) * L)) for j in range(N)]
    out.append(("state", slice(N * L, OBS_DIM)))
    return out


def _assert_state_dicts_equal(a: dict[str, th.Tensor], b: dict[str, th.Tensor]) -> None:
    assert a.keys() == b.keys()
    for key in a:
        assert torch_equal(a[key], b[key]), key


def torch_equal(x: th.Tensor, y: th.Tensor) -> bool:
    return x.shape == y.shape and x.dtype == y.dtype and th.equal(x.cpu(), y.cpu())


# --------------------------------------------------------------------------- learning


@pytest.mark.parametrize("algo_cls", [TD3, DDPG])
@pytest.mark.parametrize("share_actor_weights", [True, False])
@pytest.mark.slow
def test_learn_runs_and_changes_weights(algo_cls: type[TD3], share_actor_weights: bool) -> None:
    model = _tiny_model(algo_cls, share_actor_weights=share_actor_weights)
    assert isinstance(model.policy, CentralCriticTD3Policy)
    assert isinstance(model.actor, DecentralizedActor)
    assert isinstance(model.critic, CentralizedCritic)
    assert len(model.critic.q_networks) == (1 if algo_cls is DDPG else 2)
    actor_before = [p.detach().clone() for p in model.actor.parameters()]
    critic_before = [p.detach().clone() for p in model.critic.parameters()]

    model.learn(200)

    assert model.num_timesteps == 200
    assert model._n_updates > 0
    assert any(not th.equal(a, p) for a, p in zip(actor_before, model.actor.parameters()))
    assert any(not th.equal(c, p) for c, p in zip(critic_before, model.critic.parameters()))
    action, _ = model.predict(model.env.observation_space.sample(), deterministic=True)
    assert action.shape == (ACT_DIM,)
    assert np.all(np.abs(action) <= 1.0)


# --------------------------------------------------------------------------- decentralized execution


@pytest.mark.parametrize("share_actor_weights", [True, False])
def test_actor_uses_only_own_slice(share_actor_weights: bool) -> None:
    policy = _policy(share_actor_weights=share_actor_weights)
    g = th.Generator().manual_seed(1)
    obs = th.randn(8, OBS_DIM, generator=g)
    with th.no_grad():
        base = policy.actor(obs).reshape(8, N, A)
        for name, sl in _slices():
            perturbed = obs.clone()
            perturbed[:, sl] += 2.0 * th.randn(8, sl.stop - sl.start, generator=g)
            out = policy.actor(perturbed).reshape(8, N, A)
            for i in range(N):
                if name == f"local_{i}":
                    assert not th.allclose(out[:, i], base[:, i]), f"drone {i} ignores its own slice"
                else:
                    assert th.equal(out[:, i], base[:, i]), f"drone {i}'s action changed with {name}"


@pytest.mark.parametrize("share_actor_weights", [True, False])
def test_actor_gradient_isolated_per_drone(share_actor_weights: bool) -> None:
    policy = _policy(share_actor_weights=share_actor_weights)
    obs = th.randn(4, OBS_DIM, requires_grad=True)
    out = policy.actor(obs).reshape(4, N, A)
    out[:, 1].sum().backward()
    grad = obs.grad
    assert grad is not None
    assert th.count_nonzero(grad[:, L : 2 * L]) > 0
    assert th.count_nonzero(grad[:, :L]) == 0
    assert th.count_nonzero(grad[:, 2 * L :]) == 0


@pytest.mark.parametrize("n_critics", [1, 2])
def test_critic_depends_on_every_slice_and_action(n_critics: int) -> None:
    policy = _policy(n_critics=n_critics)
    assert len(policy.critic.q_networks) == n_critics
    g = th.Generator().manual_seed(2)
    obs = th.randn(8, OBS_DIM, generator=g)
    act = th.rand(8, ACT_DIM, generator=g) * 2 - 1
    with th.no_grad():
        base = policy.critic(obs, act)
        assert len(base) == n_critics and base[0].shape == (8, 1)
        assert th.equal(policy.critic.q1_forward(obs, act), base[0])
        for name, sl in _slices():
            perturbed = obs.clone()
            perturbed[:, sl] += 2.0 * th.randn(8, sl.stop - sl.start, generator=g)
            for k, q in enumerate(policy.critic(perturbed, act)):
                assert not th.allclose(q, base[k]), f"critic {k} ignores {name}"
        for j in range(N):
            moved = act.clone()
            moved[:, j * A : (j + 1) * A] = -moved[:, j * A : (j + 1) * A]
            for k, q in enumerate(policy.critic(obs, moved)):
                assert not th.allclose(q, base[k]), f"critic {k} ignores drone {j}'s action"


def test_critic_without_local_obs_sees_only_state() -> None:
    policy = _policy(critic_uses_local_obs=False)
    first = policy.critic.q_networks[0][0]
    assert isinstance(first, nn.Linear) and first.in_features == S + ACT_DIM
    obs = th.randn(8, OBS_DIM)
    act = th.zeros(8, ACT_DIM)
    with th.no_grad():
        base = policy.critic(obs, act)
        local_changed = obs.clone()
        local_changed[:, : N * L] += 3.0
        for q, b in zip(policy.critic(local_changed, act), base):
            assert th.equal(q, b)
        state_changed = obs.clone()
        state_changed[:, N * L :] += 3.0
        for q, b in zip(policy.critic(state_changed, act), base):
            assert not th.allclose(q, b)


def test_default_critic_input_size_includes_all_local_obs() -> None:
    policy = _policy()
    first = policy.critic.q_networks[0][0]
    assert isinstance(first, nn.Linear) and first.in_features == S + N * L + ACT_DIM


# --------------------------------------------------------------------------- per-drone weights


def test_per_drone_weights_are_independent_and_batched_equals_manual() -> None:
    policy = _policy(share_actor_weights=False)
    layers = [m for m in policy.actor.mu if isinstance(m, BatchedLinear)]
    assert [tuple(m.weight.shape) for m in layers] == [(N, L, 16), (N, 16, A)]
    assert not any(isinstance(m, nn.Linear) for m in policy.actor.mu)

    # Same local input for every drone -> different outputs, since each drone has its own weights.
    local = th.randn(6, L)
    obs = th.cat([local.repeat(1, N), th.randn(6, S)], dim=1)
    with th.no_grad():
        out = policy.actor(obs).reshape(6, N, A)
    for i in range(N):
        for j in range(i + 1, N):
            assert not th.allclose(out[:, i], out[:, j]), f"drones {i} and {j} share weights"

    # Batched einsum equals a manual per-drone MLP.
    obs = th.randn(6, OBS_DIM)
    with th.no_grad():
        batched = policy.actor(obs).reshape(6, N, A)
        for i in range(N):
            h = obs[:, i * L : (i + 1) * L]
            h = th.relu(h @ layers[0].weight[i] + layers[0].bias[i])
            h = th.tanh(h @ layers[1].weight[i] + layers[1].bias[i])
            assert th.allclose(batched[:, i], h, atol=1e-6), f"drone {i}"


def test_shared_weights_give_same_output_for_same_local_input() -> None:
    policy = _policy(share_actor_weights=True)
    assert not any(isinstance(m, BatchedLinear) for m in policy.actor.mu)
    local = th.randn(6, L)
    obs = th.cat([local.repeat(1, N), th.randn(6, S)], dim=1)
    with th.no_grad():
        out = policy.actor(obs).reshape(6, N, A)
        linears = [m for m in policy.actor.mu if isinstance(m, nn.Linear)]
        manual = th.tanh(linears[1](th.relu(linears[0](local))))
    for i in range(N):
        assert th.allclose(out[:, i], manual, atol=1e-6)


def test_batched_linear_groups_do_not_mix() -> None:
    layer = BatchedLinear(3, 4, 2)
    x = th.randn(5, 3, 4)
    y = layer(x)
    for k in range(3):
        assert th.allclose(y[:, k], x[:, k] @ layer.weight[k] + layer.bias[k], atol=1e-6)


# --------------------------------------------------------------------------- save / load


@pytest.mark.parametrize("algo_cls", [TD3, DDPG])
@pytest.mark.parametrize("share_actor_weights", [True, False])
def test_save_load_round_trip(tmp_path, algo_cls: type[TD3], share_actor_weights: bool) -> None:
    model = _tiny_model(algo_cls, share_actor_weights=share_actor_weights, seed=3)
    model.learn(120)
    path = tmp_path / "model.zip"
    model.save(path)

    loaded = algo_cls.load(path, device="cpu")
    assert type(loaded) is algo_cls
    assert isinstance(loaded.policy, CentralCriticTD3Policy)
    assert loaded.policy.n_agents == N and loaded.policy.local_obs_dim == L
    assert loaded.policy.share_actor_weights is share_actor_weights
    assert len(loaded.critic.q_networks) == len(model.critic.q_networks)
    _assert_state_dicts_equal(model.policy.state_dict(), loaded.policy.state_dict())

    obs = np.stack([model.observation_space.sample() for _ in range(10)])
    a1, _ = model.predict(obs, deterministic=True)
    a2, _ = loaded.predict(obs, deterministic=True)
    np.testing.assert_array_equal(a1, a2)


def test_policy_save_load_keeps_new_kwargs(tmp_path) -> None:
    policy = _policy(share_actor_weights=False, critic_uses_local_obs=False, n_critics=1)
    params = policy._get_constructor_parameters()
    for key, value in dict(n_agents=N, local_obs_dim=L, share_actor_weights=False, critic_uses_local_obs=False).items():
        assert params[key] == value, key
    path = tmp_path / "policy.pth"
    policy.save(str(path))
    loaded = CentralCriticTD3Policy.load(str(path), device="cpu")
    assert loaded.share_actor_weights is False and loaded.critic_uses_local_obs is False
    _assert_state_dicts_equal(policy.state_dict(), loaded.state_dict())
    obs = th.randn(4, OBS_DIM)
    with th.no_grad():
        assert th.equal(policy.actor(obs), loaded.actor(obs))


# --------------------------------------------------------------------------- presets


def _hidden_sizes(seq: nn.Sequential) -> list[int]:
    outs = []
    for m in seq:
        if isinstance(m, nn.Linear):
            outs.append(m.out_features)
        elif isinstance(m, BatchedLinear):
            outs.append(m.out_features)
    return outs[:-1]


def _common_preset_checks(model: TD3) -> None:
    assert isinstance(model.policy, CentralCriticTD3Policy)
    assert _hidden_sizes(model.actor.mu) == [256]
    assert model.actor.mu[0].in_features == L
    for q in model.critic.q_networks:
        assert _hidden_sizes(q) == [512]
    assert model.learning_rate == pytest.approx(1e-3)
    assert model.actor.optimizer.param_groups[0]["lr"] == pytest.approx(1e-3)
    assert model.critic.optimizer.param_groups[0]["lr"] == pytest.approx(1e-3)
    assert model.batch_size == 32
    assert model.train_freq.frequency == 5 and model.train_freq.unit == TrainFrequencyUnit.STEP
    assert model.gradient_steps == 1
    assert model.gamma == pytest.approx(0.95)
    assert model.tau == pytest.approx(0.01)
    assert model.buffer_size == 1_000_000
    assert model.learning_starts == 2000  # chosen: docs/experiments.md
    assert model.actor.preactivation_penalty == pytest.approx(0.1)
    assert model.actor.output_init_scale == 0.0
    assert isinstance(model.action_noise, NormalActionNoise)
    np.testing.assert_allclose(model.action_noise._sigma, np.full(ACT_DIM, 0.1))
    np.testing.assert_allclose(model.action_noise._mu, np.zeros(ACT_DIM))


def test_preset_maddpg_builds_ddpg() -> None:
    model = make_model("maddpg", TeamEnv(), n_agents=N, local_obs_dim=L, seed=0)
    # SB3's DDPG with the leaner, arithmetic-preserving train (tests/test_fast_update.py)
    assert type(model) is CentralCriticDDPG and isinstance(model, DDPG)
    assert len(model.critic.q_networks) == 1
    assert model.policy_delay == 1
    # SB3's DDPG keeps a nominal target_policy_noise but clips it to 0: no target smoothing.
    assert model.target_noise_clip == 0.0
    _common_preset_checks(model)
    p = PRESETS["maddpg"]
    assert (p.algorithm, p.n_critics, p.policy_delay, p.target_policy_noise) == ("DDPG", 1, 1, 0.0)


def test_preset_matd3_builds_td3() -> None:
    model = make_model("matd3", TeamEnv(), n_agents=N, local_obs_dim=L, seed=0)
    assert type(model) is CentralCriticTD3 and isinstance(model, TD3)
    assert len(model.critic.q_networks) == 2
    assert model.policy_delay == 2
    assert model.target_policy_noise == pytest.approx(0.2)
    assert model.target_noise_clip == pytest.approx(0.5)
    _common_preset_checks(model)


@pytest.mark.parametrize("name", sorted(n for n, p in PRESETS.items() if isinstance(p, AlgoPreset)))
def test_make_model_tiny_overrides_apply_and_train(name: str) -> None:
    model = make_model(
        name,
        TeamEnv(),
        n_agents=N,
        local_obs_dim=L,
        seed=1,
        overrides={"batch_size": 8, "learning_starts": 20, "buffer_size": 500, "verbose": 0},
        actor_hidden=(16,),
        critic_hidden=(32,),
        share_actor_weights=False,
    )
    assert model.batch_size == 8 and model.learning_starts == 20 and model.buffer_size == 500
    assert _hidden_sizes(model.actor.mu) == [16]
    assert all(_hidden_sizes(q) == [32] for q in model.critic.q_networks)
    assert isinstance(model.actor.mu[0], BatchedLinear)
    model.learn(60)
    assert model._n_updates > 0


def test_presets_are_frozen_dataclasses() -> None:
    assert set(PRESETS) == {"maddpg", "matd3", "mappo"}
    with pytest.raises(dataclasses.FrozenInstanceError):
        PRESETS["matd3"].batch_size = 64  # type: ignore[misc]
    custom = dataclasses.replace(PRESETS["matd3"], name="custom", actor_hidden=(8,), critic_hidden=(8,))
    model = make_model(custom, TeamEnv(), n_agents=N, local_obs_dim=L, overrides={"buffer_size": 100})
    assert type(model) is CentralCriticTD3 and _hidden_sizes(model.actor.mu) == [8]


# --------------------------------------------------------------------------- validation


def _spaces(obs_dim: int = OBS_DIM, act_dim: int = ACT_DIM):
    return spaces.Box(-1, 1, (obs_dim,), np.float32), spaces.Box(-1, 1, (act_dim,), np.float32)


@pytest.mark.parametrize(
    ("kwargs", "spaces_kwargs", "field"),
    [
        (dict(n_agents=N, local_obs_dim=8), {}, "local_obs_dim"),  # 3*8 = 24 > 22
        (dict(n_agents=4, local_obs_dim=L), {}, "n_agents"),  # 9 actions not divisible by 4
        (dict(n_agents=N, local_obs_dim=L), dict(act_dim=10), "n_agents"),
        (dict(local_obs_dim=L), {}, "n_agents"),
        (dict(n_agents=N), {}, "local_obs_dim"),
        (dict(n_agents=0, local_obs_dim=L), {}, "n_agents"),
        (dict(n_agents=N, local_obs_dim=-1), {}, "local_obs_dim"),
        (dict(n_agents=N, local_obs_dim=L, features_extractor_class=NatureCNN), {}, "features_extractor_class"),
        (dict(n_agents=N, local_obs_dim=L, net_arch=dict(pi=[8])), {}, "net_arch"),
        (dict(n_agents=N, local_obs_dim=L, n_critics=0), {}, "n_critics"),
        (dict(n_agents=N, local_obs_dim=L, critic_uses_local_obs=False), dict(obs_dim=N * L), "critic_uses_local_obs"),
    ],
)
def test_policy_bad_kwargs_raise_value_error(kwargs: dict, spaces_kwargs: dict, field: str) -> None:
    obs_space, act_space = _spaces(**spaces_kwargs)
    with pytest.raises(ValueError, match=field):
        CentralCriticTD3Policy(obs_space, act_space, lambda _: 1e-3, **kwargs)


def test_bad_policy_kwargs_through_td3_raise() -> None:
    with pytest.raises(ValueError, match="local_obs_dim"):
        TD3(CentralCriticTD3Policy, TeamEnv(), policy_kwargs=dict(n_agents=N, local_obs_dim=L + 3))


def test_state_block_may_be_empty_when_critic_uses_local_obs() -> None:
    obs_space, act_space = _spaces(obs_dim=N * L)
    policy = CentralCriticTD3Policy(obs_space, act_space, lambda _: 1e-3, n_agents=N, local_obs_dim=L, net_arch=[8])
    assert policy.layout.state_dim == 0
    assert policy.actor(th.zeros(2, N * L)).shape == (2, ACT_DIM)
    assert policy.actor.features_extractor.__class__ is FlattenExtractor


def test_make_model_unknown_preset_names_it() -> None:
    with pytest.raises(ValueError, match="no_such_preset"):
        make_model("no_such_preset", TeamEnv(), n_agents=N, local_obs_dim=L)


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        (dict(batch_size=0), "batch_size"),
        (dict(train_freq=0), "train_freq"),
        (dict(gamma=1.5), "gamma"),
        (dict(tau=0.0), "tau"),
        (dict(learning_rate=-1.0), "learning_rate"),
        (dict(action_noise_sigma=-0.1), "action_noise_sigma"),
        (dict(actor_hidden=(0,)), "actor_hidden"),
        (dict(critic_hidden=[512]), "critic_hidden"),
        (dict(learning_starts=-1), "learning_starts"),
        (dict(algorithm="SAC"), "algorithm"),
        (dict(policy_delay=2), "policy_delay"),  # DDPG cannot delay
        (dict(target_policy_noise=0.2), "target_policy_noise"),  # DDPG has no smoothing
    ],
)
def test_preset_bad_values_raise_value_error(changes: dict, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        dataclasses.replace(PRESETS["maddpg"], **changes)


def test_make_model_bad_override_names_field() -> None:
    with pytest.raises(ValueError, match="batch_size"):
        make_model("matd3", TeamEnv(), n_agents=N, local_obs_dim=L, overrides={"batch_size": -4})
    with pytest.raises(ValueError, match="net_arch"):
        make_model("matd3", TeamEnv(), n_agents=N, local_obs_dim=L, net_arch=[8])
    with pytest.raises(ValueError, match="local_obs_dim"):
        make_model("matd3", TeamEnv(), n_agents=N, local_obs_dim=L * N + S + 1)



@pytest.mark.parametrize("share_actor_weights", [True, False])
def test_inference_forward_equals_the_training_forward_bit_for_bit(share_actor_weights: bool) -> None:
    """Without autograd the actor runs its first layer on a contiguous copy of the drones' slices (faster
    for many rows); the actions are the same bits as the forward that training runs."""
    from selfplay.teamview.team_env import TeamEnv, team_layout

    env = TeamEnv("red", "idle")
    n, local, _ = team_layout(env.config)
    model = make_model("maddpg", env, n_agents=n, local_obs_dim=local, seed=0, overrides={"output_init_scale": None},
                       share_actor_weights=share_actor_weights)
    actor = model.policy.actor
    for batch in (1, 7, 64, 256):
        obs = th.as_tensor(np.random.default_rng(batch).normal(size=(batch, env.observation_space.shape[0])).astype(np.float32))
        with th.inference_mode():
            fast = actor(obs)
        trained = actor(obs).detach()
        assert th.equal(fast.view(th.int32), trained.view(th.int32)), batch


@pytest.mark.parametrize("share_actor_weights", [True, False])
def test_the_networks_layer_by_layer_forward_is_the_module_call_bit_for_bit(share_actor_weights: bool) -> None:
    """Actor and critic run their layers' ``forward`` (``run_layers``): the numbers of calling the modules, with
    autograd on (the training forward, the pre-tanh penalty's path) and off."""
    from selfplay.teamview.team_env import TeamEnv, team_layout

    env = TeamEnv("red", "idle")
    n, local, _ = team_layout(env.config)
    model = make_model("matd3", env, n_agents=n, local_obs_dim=local, seed=0, overrides={"output_init_scale": None},
                       share_actor_weights=share_actor_weights, actor_hidden=(32, 16))
    actor, critic = model.policy.actor, model.policy.critic
    obs = th.as_tensor(np.random.default_rng(0).normal(size=(9, env.observation_space.shape[0])).astype(np.float32))
    local_obs = actor.local_observations(obs)
    for grad in (True, False):
        with th.set_grad_enabled(grad):
            modules = actor.mu(local_obs.contiguous() if not grad else local_obs).reshape(9, -1)
            assert th.equal(actor(obs).view(th.int32), modules.view(th.int32)), grad
            q_in = critic.q_input(obs, modules)
            for ours, theirs in zip(critic(obs, modules), (q(q_in) for q in critic.q_networks)):
                assert th.equal(ours.view(th.int32), theirs.view(th.int32)), grad


def test_removed_preset_fields_read_as_absent_at_their_default_and_are_refused_when_on() -> None:
    from policies.presets import REMOVED_FIELDS, without_removed_fields

    recorded = {**dataclasses.asdict(PRESETS["maddpg"]), **REMOVED_FIELDS}
    assert without_removed_fields(recorded) == dataclasses.asdict(PRESETS["maddpg"])
    for name, on in (("grad_clip_norm", 0.5), ("adam_fused", True), ("action_noise_kind", "ornstein_uhlenbeck"),
                     ("n_steps", 3), ("critic_layer_norm", 1), ("actor_average_tau", 0.001)):
        with pytest.raises(ValueError, match=f"{name}={on!r} was removed"):
            without_removed_fields({**recorded, name: on}, "snapshot x")
    assert not set(REMOVED_FIELDS) & {f.name for f in dataclasses.fields(AlgoPreset)}
    # make_model's overrides: dropped at their default, refused when on
    model = make_model("maddpg", TeamEnv(), n_agents=N, local_obs_dim=L, overrides={"n_steps": 1, "adam_fused": False})
    assert model.n_steps == 1
    with pytest.raises(ValueError, match="fast_arithmetic"):
        make_model("maddpg", TeamEnv(), n_agents=N, local_obs_dim=L, overrides={"fast_arithmetic": True})


def test_removed_policy_kwargs_load_at_their_default_and_are_refused_when_on(tmp_path) -> None:
    obs_space, act_space = _spaces()
    policy = CentralCriticTD3Policy(obs_space, act_space, lambda _: 1e-3, n_agents=N, local_obs_dim=L,
                                    actor_average_tau=None, critic_layer_norm=False)
    assert "actor_average_tau" not in policy._get_constructor_parameters()
    for name, on in (("actor_average_tau", 0.01), ("critic_layer_norm", True)):
        with pytest.raises(ValueError, match=name):
            CentralCriticTD3Policy(obs_space, act_space, lambda _: 1e-3, n_agents=N, local_obs_dim=L, **{name: on})
    with pytest.raises(TypeError, match="no_such_kwarg"):
        CentralCriticTD3Policy(obs_space, act_space, lambda _: 1e-3, n_agents=N, local_obs_dim=L, no_such_kwarg=1)
    # a policy saved with them at their default (what the code before wrote) loads
    path = tmp_path / "policy.pth"
    policy.save(str(path))
    saved = th.load(str(path), weights_only=False)
    saved["data"].update(actor_average_tau=None, critic_layer_norm=False)
    th.save(saved, str(path))
    loaded = CentralCriticTD3Policy.load(str(path), device="cpu")
    _assert_state_dicts_equal(policy.state_dict(), loaded.state_dict())
