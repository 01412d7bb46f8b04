"""SB3's private members live in one module, :mod:`policies.sb3_adapter`, and the league counts gradient steps.

* Every private member the adapter relies on (:data:`~policies.sb3_adapter.RELIED_ON`, and the hooks the policies
  override, :data:`~policies.sb3_adapter.HOOKS`) exists on freshly built SB3 objects with the expected kind, so an
  SB3 upgrade that renames or removes one fails here, naming it; so do the rollout's local variables
  :func:`~policies.sb3_adapter.store_stopping_step` reads.
* No module of ``selfplay/`` or ``policies/`` but the adapter uses one of those members, nor one of the private
  members public API replaced (an ``ast`` scan, failing with ``file:line``).
* :class:`~policies.sb3_adapter.GradientStepCounter` counts optimizer steps: for TD3 (SB3's ``train`` and the
  project's fast one) the critic optimizer's steps, for PPO ``n_epochs`` x minibatches, and fewer when PPO stops an
  update early (``target_kl``), where a formula over epochs would not.
"""

from __future__ import annotations

import ast
import inspect
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import stable_baselines3 as sb3
import torch as th
from stable_baselines3 import DDPG, PPO, TD3
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.noise import NormalActionNoise

from policies import sb3_adapter
from policies.presets import make_model
from policies.sb3_adapter import HOOKS, RELIED_ON, ROLLOUT_LOCALS, GradientStepCounter
from selfplay.league.training import StopAfterEpisodes
from selfplay.teamview.team_env import TeamEnv

ROOT = Path(__file__).resolve().parents[1]
ADAPTER = ROOT / "policies" / "sb3_adapter.py"
SOURCES = sorted(p for folder in ("selfplay", "policies") for p in (ROOT / folder).rglob("*.py") if p != ADAPTER)

REPLACED = ("_last_obs", "_last_episode_starts", "_wrap_env", "_seeds", "_reset_seeds", "_reset_options",
            "_get_indices", "_update_features_extractor", "_current_progress_remaining", "_logger",
            "_total_timesteps", "_vec_normalize_env")
"""SB3 private members public API does the work of (``set_env``, ``get_env``, ``VecEnv.seed``,
``make_features_extractor``, ``logger``, ...): no module uses them, the adapter included."""



def tiny() -> dict:
    """Small-net settings (a fresh dict: SB3 adds to the ``policy_kwargs`` it is given)."""
    return dict(policy_kwargs=dict(net_arch=[8]), seed=0, device="cpu", verbose=0)


def pendulum(max_steps: int = 200) -> gym.Env:
    return gym.wrappers.TimeLimit(gym.make("Pendulum-v1").unwrapped, max_episode_steps=max_steps)


def tiny_td3(cls=TD3, **kwargs):
    return cls("MlpPolicy", pendulum(), learning_starts=10, batch_size=8, buffer_size=500, **{**tiny(), **kwargs})


def tiny_ppo(**kwargs):
    return PPO("MlpPolicy", pendulum(), **{**dict(n_steps=16, batch_size=6, n_epochs=3), **tiny(), **kwargs})


# ---------------------------------------------------------------------------------------------- what SB3 must have
def owners(owner: str) -> list[tuple[str, object]]:
    """(description, fresh SB3 object) of each thing an adapter member is read from."""
    if owner in ("algorithm", "off_policy"):
        models = [("DDPG", tiny_td3(DDPG)), ("TD3", tiny_td3())]
        return models + ([("PPO", tiny_ppo())] if owner == "algorithm" else [])
    if owner == "policy":
        return [(f"{name}'s policy", model.policy) for name, model in owners("algorithm")]
    if owner == "actor_critic_policy":
        return [("PPO's policy", tiny_ppo().policy), ("TD3's policy", tiny_td3().policy)]
    if owner == "normal_noise":
        return [("NormalActionNoise", NormalActionNoise(np.zeros(2), np.full(2, 0.1)))]
    raise AssertionError(f"unknown owner {owner!r}")


def check_member(member) -> None:
    for where, obj in owners(member.owner):
        message = (f"SB3 {sb3.__version__}: {where} has no {member.kind} {member.name!r}, which "
                   f"policies/sb3_adapter.py relies on; adapt the adapter's function that uses it")
        if member.kind == "keyword":
            assert member.name in inspect.signature(type(obj).__init__).parameters, message
        elif member.kind == "method":
            assert callable(getattr(obj, member.name, None)), message
        else:
            assert member.kind == "attribute", member
            assert hasattr(obj, member.name) and not callable(getattr(obj, member.name)), message


@pytest.mark.parametrize("member", RELIED_ON + tuple(h for h in HOOKS if h not in RELIED_ON),
                         ids=lambda m: f"{m.owner}.{m.name}")
def test_every_sb3_private_member_the_adapter_relies_on_exists(member):
    check_member(member)


def test_the_member_check_fails_naming_a_member_sb3_lacks():
    renamed = sb3_adapter.PrivateMember("_n_updatez", "algorithm", "attribute")
    with pytest.raises(AssertionError, match="'_n_updatez'"):
        check_member(renamed)
    with pytest.raises(AssertionError, match="'_store_transition'"):  # a method where a value is expected
        check_member(sb3_adapter.PrivateMember("_store_transition", "off_policy", "attribute"))


class _Locals(BaseCallback):
    def __init__(self):
        super().__init__()
        self.keys: set[str] = set()

    def _on_step(self) -> bool:
        self.keys = set(self.locals)
        return False


def test_the_rollout_locals_the_adapter_reads_exist():
    callback = _Locals()
    tiny_td3().learn(1, callback=callback)
    missing = [name for name in ROLLOUT_LOCALS if name not in callback.keys]
    assert not missing, (f"SB3 {sb3.__version__}'s collect_rollouts no longer has the local variables {missing} "
                         "that policies/sb3_adapter.store_stopping_step reads")


def test_stopping_at_an_episode_end_stores_its_last_transition():
    model = TD3("MlpPolicy", pendulum(max_steps=5), learning_starts=100, buffer_size=50, **tiny())
    callback = StopAfterEpisodes(2)
    model.learn(10 ** 6, callback=callback)
    assert callback.steps == 10 and model.num_timesteps == 10
    assert model.replay_buffer.size() == 10  # both episodes whole, their last steps included
    assert model.replay_buffer.timeouts[[4, 9], 0].all()  # stored as truncations (TimeLimit)
    assert model.ep_info_buffer is not None


# ---------------------------------------------------------------------------------------------- nobody else uses them
def _defined_in_class(node: ast.ClassDef) -> set[str]:
    """Names the class itself defines: methods, and attributes it assigns on self."""
    names = {item.name for item in node.body if isinstance(item, (ast.FunctionDef, ast.AsyncFunctionDef))}
    for sub in ast.walk(node):
        targets = sub.targets if isinstance(sub, ast.Assign) else [sub.target] if isinstance(sub, ast.AnnAssign) \
            else []
        for target in targets:
            for t in ast.walk(target):
                if isinstance(t, ast.Attribute) and isinstance(t.value, ast.Name) and t.value.id == "self":
                    names.add(t.attr)
    return names


def private_uses(source: str, names: set[str], dict_updates: bool = True) -> list[tuple[int, str]]:
    """(line, what) of every use of one of ``names`` as an attribute or a keyword argument, and (``dict_updates``)
    of ``X.__dict__.update`` on something other than ``self`` (setting an object's private state wholesale).

    Not a use: ``super().name`` inside ``def name`` (an override of SB3's hook extending it), and ``self.name`` in a
    class that defines ``name`` itself (its own method or attribute)."""
    tree = ast.parse(source)
    parents: dict[ast.AST, ast.AST] = {}
    for node in ast.walk(tree):
        for child in ast.iter_child_nodes(node):
            parents[child] = node

    def enclosing(node, kind):
        while node in parents:
            node = parents[node]
            if isinstance(node, kind):
                return node
        return None

    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.keyword) and node.arg in names:
            found.append((node.value.lineno, f"keyword {node.arg}="))
        if not isinstance(node, ast.Attribute):
            continue
        dict_of = node.value.value if isinstance(node.value, ast.Attribute) and node.value.attr == "__dict__" else None
        if dict_updates and node.attr == "update" and dict_of is not None \
                and not (isinstance(dict_of, ast.Name) and dict_of.id == "self"):
            found.append((node.lineno, f"{ast.unparse(node.value)}.update"))
        if node.attr not in names:
            continue
        receiver = node.value
        if isinstance(receiver, ast.Call) and isinstance(receiver.func, ast.Name) and receiver.func.id == "super":
            function = enclosing(node, (ast.FunctionDef, ast.AsyncFunctionDef))
            if function is not None and function.name == node.attr:
                continue
        if isinstance(receiver, ast.Name) and receiver.id == "self":
            owner = enclosing(node, ast.ClassDef)
            if owner is not None and node.attr in _defined_in_class(owner):
                continue
        found.append((node.lineno, ast.unparse(node)))
    return found


SCANNED = {m.name for m in RELIED_ON + HOOKS} | set(REPLACED)


def test_no_module_but_the_adapter_uses_an_sb3_private_member():
    uses = [f"{path.relative_to(ROOT)}:{line}: {what}" for path in SOURCES
            for line, what in private_uses(path.read_text(encoding="utf-8"), SCANNED)]
    assert not uses, ("SB3 private members used outside policies/sb3_adapter.py (move them there, or use SB3's "
                      "public API):\n" + "\n".join(uses))


def test_the_adapter_uses_no_member_public_api_replaced():
    uses = private_uses(ADAPTER.read_text(encoding="utf-8"), set(REPLACED), dict_updates=False)
    assert not uses, f"policies/sb3_adapter.py uses {uses}, which public API does"


def test_the_scan_finds_a_private_use_and_passes_overrides_and_own_names():
    bad = ("class A:\n"
           "    def train(self):\n"
           "        self._n_updates += 1\n"  # an SB3 attribute the class does not own (a mixin of TD3's)
           "def f(model, data):\n"
           "    model._setup_model()\n"
           "    model.__dict__.update(data)\n"
           "    return TD3(_init_setup_model=False)\n"
           "class B(TD3):\n"
           "    def train(self):\n"
           "        super()._setup_model()\n")  # a private method of SB3's, not this method's own name
    assert [line for line, _ in private_uses(bad, SCANNED)] == [3, 5, 6, 7, 10]
    fine = ("class P:\n"
            "    def _get_constructor_parameters(self):\n"
            "        return super()._get_constructor_parameters()\n"  # extends SB3's hook
            "    def _predict(self, obs):\n"
            "        return obs\n"
            "    def predict(self, obs):\n"
            "        self._last_obs = obs\n"  # the class's own attribute, SB3's name
            "        return self._predict(self._last_obs)\n")  # its own override
    assert private_uses(fine, SCANNED) == []


# ---------------------------------------------------------------------------------------------- counting gradient steps
class _StepCount:
    """An independent count of an optimizer's steps: a second hook."""

    def __init__(self, optimizer: th.optim.Optimizer):
        self.steps = 0
        self.handle = optimizer.register_step_post_hook(self._count)

    def _count(self, *args):
        self.steps += 1


def test_the_counter_counts_td3_critic_optimizer_steps():
    model = tiny_td3(policy_delay=2)
    critic, actor = _StepCount(model.critic.optimizer), _StepCount(model.actor.optimizer)
    updates_before = model._n_updates
    with GradientStepCounter(model) as counter:
        model.learn(30)
    assert counter.optimizer is model.policy.critic.optimizer
    assert counter.steps == critic.steps == model._n_updates - updates_before == 30 - 10
    assert actor.steps == counter.steps // 2  # the actor waits out the policy delay
    model.learn(5, reset_num_timesteps=False)
    assert counter.steps == 20 and critic.steps == 25  # closed: it counts no more


def test_the_counter_counts_the_fast_update_path():
    model = make_model("matd3", TeamEnv("red", "idle", max_steps=20), seed=0, actor_hidden=(8,), critic_hidden=(8,),
                       overrides={"learning_starts": 10, "batch_size": 8, "buffer_size": 200})
    assert model.fast_update_applies()
    critic = _StepCount(model.critic.optimizer)
    updates_before = model._n_updates
    with GradientStepCounter(model) as counter:
        model.learn(25)
    assert counter.steps == critic.steps == model._n_updates - updates_before > 0


def test_the_counter_counts_ppo_minibatch_steps_not_epochs():
    model = tiny_ppo()
    independent = _StepCount(model.policy.optimizer)
    updates_before = model._n_updates
    with GradientStepCounter(model) as counter:
        model.learn(16)  # one rollout of 16 steps, one update: 3 epochs of minibatches of 6, 6 and 4
    assert counter.optimizer is model.policy.optimizer
    assert counter.steps == independent.steps == 3 * math.ceil(16 / 6) == 9
    assert model._n_updates - updates_before == 3  # SB3's counter: epochs


def test_the_counter_counts_a_ppo_update_stopped_early():
    model = tiny_ppo(target_kl=1e-12)  # PPO stops the update at the first minibatch past it
    independent = _StepCount(model.policy.optimizer)
    updates_before = model._n_updates
    with GradientStepCounter(model) as counter:
        model.learn(16)
    epochs = model._n_updates - updates_before
    assert counter.steps == independent.steps < epochs * math.ceil(16 / 6)  # what a formula over epochs says


def test_the_counter_refuses_a_model_without_an_optimizer():
    class NoOptimizer:
        policy = th.nn.Linear(1, 1)

    with pytest.raises(ValueError, match="no critic or policy optimizer"):
        GradientStepCounter(NoOptimizer())
