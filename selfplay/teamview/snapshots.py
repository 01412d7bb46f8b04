"""Policy snapshots anyone can open safely: the snapshot format.

Policy snapshots (what the league writes every round, what a user loads to play)
==================================================================================

=================  ==========================================================================================
File               ``round_XXX.safetensors``: one `safetensors <https://huggingface.co/docs/safetensors>`_
                   file; the policy's tensors (``actor.*``, and ``critic.*`` / targets where kept) plus a
                   JSON header. Nothing in it is pickled, and nothing pickled is read to load it.
Header             ``__metadata__["uav_selfplay"]``: a JSON object (format ``uav-selfplay-policy``,
                   ``format_version`` 1) with what rebuilds the policy: ``algorithm`` (``DDPG`` / ``TD3`` /
                   ``PPO``), ``policy_class`` (``CentralCriticTD3Policy``), ``policy_kwargs`` (classes by name from a
                   fixed list, e.g. ``"activation_fn": "ReLU"``), ``algorithm_kwargs`` (the SB3
                   hyper-parameters, to rebuild a trainable model; null for ``PPO``, whose snapshot
                   holds the actor only), ``preset`` (``{"name", "values"}`` of
                   :class:`policies.presets.AlgoPreset` / ``OnPolicyPreset``, or null), ``layout``
                   (``n_agents``, ``local_obs_dim``, ``state_dim``, ``agent_action_dim``), ``observation_space`` /
                   ``action_space`` as numbers (``shape``, ``dtype``, ``low``, ``high``), ``env``
                   (``{"id": "uav_confrontation_v0", "revision": 2}``), ``scenario``, ``env_config`` (the
                   :class:`envs.config.UAVConfig` it was trained in, or null), ``parts``, ``team`` and
                   ``round`` (league snapshots), ``actor_source`` (``online``: the stored actor is the
                   one that trained; ``mean``: a PPO policy's mean action; older files may say ``target``
                   or ``average``, the actor they stored), ``written_by``.
Integrity          ``__metadata__["content_sha256"]``: SHA-256 of the JSON text and of every tensor (name,
                   dtype, shape, bytes, in name order). A changed byte anywhere that matters is refused.
                   It detects corruption and edits, it is not a signature: safety comes from the format
                   (numbers and JSON only), not from the hash.
Refusals           :class:`ValueError` naming the file and the problem: a truncated file, a file that is
                   not a snapshot, a hash mismatch, an unknown class name, tensors that do not fit the
                   described policy, a preset with a removed option switched on
                   (:data:`policies.presets.REMOVED_FIELDS`), and (:meth:`SnapshotInfo.check_fits`) a
                   snapshot that does not fit the env it is asked to play in (another env id or
                   revision, another team layout, another observation or action size).
=================  ==========================================================================================

* :func:`save_snapshot` writes one (atomic); ``parts=("actor",)`` keeps what is needed to play (the league's
  per-round snapshots), the default keeps all four networks and round-trips exactly.
* :func:`load_policy` rebuilds the SB3 policy, :func:`load_model` a full SB3 model (fresh optimizers, empty
  replay buffer), :func:`read_info` only the header, :func:`load_policy_and_info` both; :func:`list_snapshots`
  (also named ``list``) lists a league run directory's snapshots
  (:func:`selfplay.teamview.opponents.load_snapshot` loads one as a player).
* Older snapshots are SB3 ``.zip`` files whose ``data`` entry holds cloudpickled Python objects: loading
  one runs whatever code was put there. They are refused unless ``trust=True``;
  ``python -m selfplay.teamview.snapshots export PATH.zip|RUN_DIR --trust`` converts them once.

Every file is written to a temporary name in the same folder and renamed into place, so a reader never
sees a half-written file.
"""

from __future__ import annotations

import argparse
import builtins
import dataclasses
import hashlib
import json
import math
import os
import re
import sys
import tempfile
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import DDPG, TD3
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.torch_layers import FlattenExtractor
from torch import nn

from envs.uav_confrontation_v0 import ENV_NAME, ENV_REVISION
from policies import sb3_adapter
from policies.central_critic import CentralCriticTD3Policy
from policies.central_value import CentralValuePPOPolicy
from policies.presets import without_removed_fields

__all__ = ["ALGORITHMS", "FORMAT", "FORMAT_VERSION", "SUFFIX", "LEGACY_SUFFIX", "SNAPSHOT_PARTS", "SnapshotEntry",
           "SnapshotInfo", "atomic_write", "save_snapshot", "read_info", "load_policy", "load_model",
           "load_policy_and_info", "list_snapshots", "export_zip", "export_run", "snapshot_path", "policy_parameters",
           "main"]

ALGORITHMS = {"TD3": TD3, "DDPG": DDPG}
FORMAT = "uav-selfplay-policy"
FORMAT_VERSION = 1
SUFFIX = ".safetensors"
"""The snapshot file's suffix."""
LEGACY_SUFFIX = ".zip"
"""Older snapshots: SB3 zips (pickled)."""
DEFAULT_SCENARIO = ENV_NAME
"""The scenario of every snapshot written before scenarios had names of their own."""
SNAPSHOT_PARTS = ("actor", "actor_target", "critic", "critic_target")
"""The sub-networks a snapshot can hold."""

_META_KEY = "uav_selfplay"
_HASH_KEY = "content_sha256"
_ZIP_MAGIC = b"PK\x03\x04"
_ALGO_KEY = "snapshot_algorithm"  # what older .zip snapshots recorded their algorithm under
_POLICY_CLASSES = {"CentralCriticTD3Policy": CentralCriticTD3Policy}
_CLASS_KWARGS = {  # policy_kwargs that hold classes: stored by name, rebuilt only from these lists
    "activation_fn": {c.__name__: c for c in (nn.ReLU, nn.Tanh, nn.ELU, nn.LeakyReLU, nn.SiLU, nn.GELU,
                                              nn.Sigmoid, nn.Identity)},
    "optimizer_class": {c.__name__: c for c in (th.optim.Adam, th.optim.AdamW, th.optim.SGD, th.optim.RMSprop)},
    "features_extractor_class": {"FlattenExtractor": FlattenExtractor},
}
_ROUND_NAME = re.compile(r"^round_(\d+)$")


def atomic_write(path: str | Path, write) -> None:
    """Call ``write(tmp_path)`` then rename the temporary file onto ``path`` (same folder, atomic)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    os.chmod(tmp, 0o644)  # mkstemp makes the file private; run files are ordinary readable files
    try:
        write(tmp)
        with open(tmp, "rb+") as handle:
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _algorithm_name(model) -> str:
    for name in ("DDPG", "TD3"):  # DDPG subclasses TD3: test it first
        if isinstance(model, ALGORITHMS[name]):
            return name
    raise ValueError(f"snapshots support TD3 and DDPG models, got {type(model).__name__}")


# ---------------------------------------------------------------------------------------------- describing
def _json_plain(value: Any, where: str) -> Any:
    """``value`` as plain JSON (tuples become lists); anything else is a ValueError naming ``where``."""
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        if not math.isfinite(value):
            raise ValueError(f"{where} = {value!r} is not a finite number")
        return float(value)
    if isinstance(value, (builtins.list, tuple)):
        return [_json_plain(v, f"{where}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, Mapping):
        return {str(k): _json_plain(v, f"{where}[{k!r}]") for k, v in value.items()}
    raise ValueError(f"{where} = {value!r} cannot be stored in a snapshot (only numbers, strings, lists, dicts)")


def _encode_policy_kwargs(policy_kwargs: Mapping[str, Any]) -> dict[str, Any]:
    out = {}
    for key, value in policy_kwargs.items():
        if key == "device":
            continue
        if key in _CLASS_KWARGS:
            name = getattr(value, "__name__", None)
            if _CLASS_KWARGS[key].get(name) is not value:
                raise ValueError(f"policy_kwargs[{key!r}] = {value!r} cannot be stored in a snapshot: use one of "
                                 f"{', '.join(_CLASS_KWARGS[key])}")
            out[key] = name
        else:
            out[key] = _json_plain(value, f"policy_kwargs[{key!r}]")
    return out


def _short(value: Any, limit: int = 60) -> str:
    """``repr(value)``, cut to ``limit`` characters for an error message."""
    text = repr(value)
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _decode_policy_kwargs(encoded: Mapping[str, Any], where: str) -> dict[str, Any]:
    out = dict(encoded)
    for key, known in _CLASS_KWARGS.items():
        if key in out:
            if not isinstance(out[key], str) or out[key] not in known:
                raise ValueError(f"{where}: policy_kwargs[{key!r}] = {_short(out[key])} is not one of "
                                 f"{', '.join(known)}")
            out[key] = known[out[key]]
    return out


def _bound(values: np.ndarray) -> Any:
    """One number when every entry is the same, else the list; infinities as the strings "inf" / "-inf"."""
    flat = np.asarray(values, dtype=np.float64).reshape(-1)
    items = ["inf" if v == math.inf else "-inf" if v == -math.inf else float(v) for v in flat]
    return items[0] if len(set(items)) == 1 else items


def _encode_box(space: spaces.Space, name: str) -> dict[str, Any]:
    if not isinstance(space, spaces.Box):
        raise ValueError(f"the {name} must be a gymnasium Box, got {space!r}")
    return {"type": "Box", "shape": [int(s) for s in space.shape], "dtype": str(space.dtype),
            "low": _bound(space.low), "high": _bound(space.high)}


def _decode_box(encoded: Any, name: str, where: str) -> spaces.Box:
    try:
        if encoded["type"] != "Box":
            raise ValueError(f"type {encoded['type']!r}")
        shape = tuple(int(s) for s in encoded["shape"])
        dtype = np.dtype(encoded["dtype"])
        if dtype.kind != "f":
            raise ValueError(f"dtype {dtype}")

        def bound(value):
            array = np.asarray([float(v) for v in value] if isinstance(value, builtins.list) else float(value))
            return np.broadcast_to(array, shape).astype(dtype)

        return spaces.Box(bound(encoded["low"]), bound(encoded["high"]), shape, dtype)
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{where}: its {name} is not a valid Box description ({exc})") from exc


def _action_noise(noise: Any) -> dict[str, Any] | None:
    if noise is None:
        return None
    if isinstance(noise, NormalActionNoise):
        mean, sigma = sb3_adapter.normal_noise_parameters(noise)
        return {"type": "normal", "mean": np.asarray(mean).tolist(), "sigma": np.asarray(sigma).tolist()}
    return {"type": "unsupported", "class": type(noise).__name__}


def _algorithm_kwargs(algorithm: str | None, attrs: Mapping[str, Any]) -> dict[str, Any] | None:
    """The SB3 constructor arguments of a model, read from its attributes (a live model's ``vars`` or an
    older snapshot's ``data``); ``None`` if the algorithm is unknown."""
    if algorithm not in ALGORITHMS:
        return None
    names = ["buffer_size", "learning_starts", "batch_size", "tau", "gamma", "gradient_steps", "n_steps",
             "optimize_memory_usage", "seed"]
    if algorithm == "TD3":  # DDPG fixes these itself and takes no such arguments
        names += ["policy_delay", "target_policy_noise", "target_noise_clip"]
    out: dict[str, Any] = {}
    for name in names:
        if name in attrs:
            out[name] = _json_plain(attrs[name], name)
    learning_rate = attrs.get("learning_rate")
    if callable(learning_rate):  # a schedule is stored as its starting value
        learning_rate = learning_rate(1.0)
    if learning_rate is not None:
        out["learning_rate"] = _json_plain(learning_rate, "learning_rate")
    train_freq = attrs.get("train_freq")
    if train_freq is not None:
        if isinstance(train_freq, tuple):
            unit = getattr(train_freq[1], "value", train_freq[1])
            out["train_freq"] = [int(train_freq[0]), str(unit)]
        else:
            out["train_freq"] = int(train_freq)
    buffer_kwargs = attrs.get("replay_buffer_kwargs") or {}
    out["replay_buffer_kwargs"] = {k: _json_plain(v, f"replay_buffer_kwargs[{k!r}]") for k, v in buffer_kwargs.items()
                                   if k not in ("n_steps", "gamma")}  # SB3 adds these two itself for n_steps > 1
    out["action_noise"] = _action_noise(attrs.get("action_noise"))
    return out


def _preset_record(preset: Any) -> dict[str, Any] | None:
    if preset is None:
        return None
    if dataclasses.is_dataclass(preset):
        values = dataclasses.asdict(preset)
        return {"name": values.get("name"), "values": _json_plain(values, "preset")}
    if isinstance(preset, Mapping) and "values" in preset:
        return {"name": preset.get("name"), "values": _json_plain(preset["values"], "preset")}
    raise ValueError(f"preset must be an AlgoPreset, got {preset!r}")


def _env_config_record(env_config: Any) -> dict[str, Any] | None:
    if env_config is None:
        return None
    values = env_config.to_dict() if hasattr(env_config, "to_dict") else env_config
    if not isinstance(values, Mapping):
        raise ValueError(f"env_config must be a UAVConfig or a mapping, got {env_config!r}")
    return _json_plain(values, "env_config")


def _describe(policy, policy_kwargs: Mapping[str, Any], algorithm: str | None, algorithm_kwargs: dict | None,
              parts: tuple[str, ...], preset: Any = None, env_config: Any = None, scenario: str | None = None,
              team: str | None = None, round_index: int | None = None) -> dict[str, Any]:
    if type(policy).__name__ not in _POLICY_CLASSES or not isinstance(policy, CentralCriticTD3Policy):
        raise ValueError(f"snapshots hold CentralCriticTD3Policy policies, got {type(policy).__name__}")
    layout = policy.actor.layout
    return {
        "format": FORMAT, "format_version": FORMAT_VERSION,
        "algorithm": algorithm, "policy_class": type(policy).__name__,
        "policy_kwargs": _encode_policy_kwargs(policy_kwargs),
        "algorithm_kwargs": algorithm_kwargs,
        "preset": _preset_record(preset),
        "layout": {"n_agents": layout.n_agents, "local_obs_dim": layout.local_obs_dim,
                   "state_dim": layout.state_dim, "agent_action_dim": layout.agent_action_dim},
        "observation_space": _encode_box(policy.observation_space, "observation space"),
        "action_space": _encode_box(policy.action_space, "action space"),
        # the UAV env's id and revision; another scenario's env is named by the scenario alone
        "env": ({"id": ENV_NAME, "revision": ENV_REVISION} if (scenario or DEFAULT_SCENARIO) == DEFAULT_SCENARIO
                else {"id": None, "revision": None}),
        "scenario": scenario or DEFAULT_SCENARIO,
        "env_config": _env_config_record(env_config),
        "parts": [*parts], "team": team, "round": round_index,
        "written_by": {"package": "uav-selfplay", "torch": th.__version__},
    }


def _content_hash(meta_json: str, tensors: Mapping[str, th.Tensor]) -> str:
    digest = hashlib.sha256()
    digest.update(FORMAT.encode() + b"\0" + meta_json.encode("utf-8"))
    for name in sorted(tensors):
        tensor = tensors[name].detach().cpu().contiguous()
        digest.update(f"\0{name}\0{tensor.dtype}\0{tuple(tensor.shape)}\0".encode())
        digest.update(tensor.reshape(-1).view(th.uint8).numpy().tobytes())
    return digest.hexdigest()


def _write(path: Path, metadata: dict[str, Any], tensors: dict[str, th.Tensor]) -> None:
    from safetensors.torch import save

    meta_json = json.dumps(metadata, sort_keys=True, allow_nan=False)
    tensors = {k: v.detach().cpu().contiguous().clone() for k, v in tensors.items()}
    header = {_META_KEY: meta_json, _HASH_KEY: _content_hash(meta_json, tensors)}
    payload = save(tensors, metadata=header)
    atomic_write(path, lambda tmp: Path(tmp).write_bytes(payload))


def _env_config_of(model) -> Any:
    """The UAVConfig of the env a model trains in, where it tells (a TeamEnv under SB3's wrappers)."""
    env = getattr(model, "env", None)
    if env is None:
        return None
    try:
        return env.get_attr("config")[0]
    except (AttributeError, IndexError, TypeError):
        return None


def save_snapshot(model, path: str | Path, parts: tuple[str, ...] = SNAPSHOT_PARTS, *, preset: Any = None,
                  env_config: Any = None, scenario: str | None = None, team: str | None = None,
                  round_index: int | None = None) -> None:
    """Write a weights-only snapshot of an SB3 TD3/DDPG model with a :class:`CentralCriticTD3Policy` (atomic), or of
    an SB3 PPO model with a :class:`~policies.central_value.CentralValuePPOPolicy`: then its actor alone, the mean
    action it plays, as the actor of a :class:`CentralCriticTD3Policy` (``algorithm`` ``PPO``; ``parts`` does not
    apply), which every player loads alike.

    :param path: the file, ending in ``.safetensors``.
    :param parts: which sub-networks to keep. The default keeps all of them, so the policy round-trips exactly; ``("actor",)`` keeps what is needed to play
        (the league's per-round snapshots, ~36 kB at the paper preset instead of ~1 MB). Missing parts are rebuilt as SB3 builds them: targets as copies
        of their networks, the critic freshly initialised.
    :param preset: the :class:`policies.presets.AlgoPreset` the model was built from (recorded; optional).
    :param env_config: the :class:`envs.config.UAVConfig` it trains in (default: its env's, where it tells).
    :param scenario: the scenario's name (default ``uav_confrontation_v0``).
    :param team, round_index: recorded as they are (the league's snapshots name both).
    :raises ValueError: for another suffix, unknown parts, or a model this format
        cannot describe.
    """
    path = Path(path)
    if path.suffix != SUFFIX:
        raise ValueError(f"snapshot path {str(path)!r} must end in {SUFFIX}")
    unknown = set(parts) - set(SNAPSHOT_PARTS)
    if unknown or "actor" not in parts:
        raise ValueError(f"parts must include 'actor' and be among {SNAPSHOT_PARTS}, got {parts}")
    if env_config is None:
        env_config = _env_config_of(model)
    if isinstance(model.policy, CentralValuePPOPolicy):
        # an on-policy model plays its actor's mean: the snapshot is that actor as a CentralCriticTD3Policy's
        play = model.policy.play_policy()
        state = {k: v for k, v in play.state_dict().items() if k.split(".")[0] == "actor"}
        metadata = _describe(play, model.policy.play_policy_kwargs(), "PPO", None, ("actor",), preset, env_config,
                             scenario, team, round_index)
        metadata["actor_source"] = "mean"
        _write(path, metadata, state)
        return
    algorithm = _algorithm_name(model)
    state = model.policy.state_dict()
    metadata = _describe(model.policy, model.policy_kwargs, algorithm, _algorithm_kwargs(algorithm, vars(model)),
                         parts, preset, env_config, scenario, team, round_index)
    metadata["actor_source"] = "online"
    tensors = {k: v for k, v in state.items() if k.split(".")[0] in parts}
    _write(path, metadata, tensors)


# ---------------------------------------------------------------------------------------------- reading
_ZIP_ADVICE = ("it is a zip archive (an older SB3 .zip snapshot, or another pickled format), and loading one "
               "unpickles the Python objects stored in it, which runs any code they hold; if it is an SB3 snapshot "
               "and you trust where it came from, convert it once with "
               "`python -m selfplay.teamview.snapshots export PATH --trust` (or pass trust=True)")


def _read(path: Path) -> tuple[dict[str, Any], dict[str, th.Tensor]]:
    """(metadata, tensors) of a snapshot file; no pickle is read. Raises ValueError for anything else."""
    from safetensors import SafetensorError
    from safetensors.torch import load as load_tensors

    data = path.read_bytes()
    if data[:4] == _ZIP_MAGIC:
        raise ValueError(f"{str(path)!r} is refused: {_ZIP_ADVICE}")
    if len(data) < 8:
        raise ValueError(f"{str(path)!r} is truncated or not a snapshot: {len(data)} bytes, no header")
    header_size = int.from_bytes(data[:8], "little")
    if 8 + header_size > len(data):
        raise ValueError(f"{str(path)!r} is truncated or not a snapshot: its header announces {header_size} bytes, "
                         f"the file holds {len(data) - 8} after the size field")
    try:
        header = json.loads(data[8:8 + header_size])
        meta = header.get("__metadata__") or {}
    except (ValueError, AttributeError) as exc:
        raise ValueError(f"{str(path)!r} is not a snapshot: its header is not JSON ({exc})") from exc
    if not isinstance(meta, dict) or _META_KEY not in meta or _HASH_KEY not in meta:
        raise ValueError(f"{str(path)!r} is not a uav-selfplay policy snapshot: its safetensors header has no "
                         f"{_META_KEY!r} description")
    try:
        tensors = load_tensors(data)
    except SafetensorError as exc:
        raise ValueError(f"{str(path)!r} is truncated or corrupt: {exc}") from exc
    meta_json = meta[_META_KEY]
    if _content_hash(meta_json, tensors) != meta[_HASH_KEY]:
        raise ValueError(f"{str(path)!r} was changed after it was written (content hash mismatch): refused")
    try:
        metadata = json.loads(meta_json)
    except ValueError as exc:
        raise ValueError(f"{str(path)!r}: its description is not JSON ({exc})") from exc
    if not isinstance(metadata, dict) or metadata.get("format") != FORMAT:
        raise ValueError(f"{str(path)!r} is not a {FORMAT} snapshot")
    if metadata.get("format_version") != FORMAT_VERSION:
        raise ValueError(f"{str(path)!r} has format version {metadata.get('format_version')!r}; this code reads "
                         f"version {FORMAT_VERSION}")
    return metadata, tensors


def _check_file(path: str | Path) -> Path:
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"snapshot {str(path)!r} does not exist")
    return path


def _is_zip(path: Path) -> bool:
    with open(path, "rb") as handle:
        return handle.read(4) == _ZIP_MAGIC


def _build_policy(metadata: Mapping[str, Any], where: str) -> CentralCriticTD3Policy:
    """A fresh policy as the description says (weights still to load); a recorded preset with a removed
    option switched on is refused."""
    preset = metadata.get("preset")
    if isinstance(preset, dict) and isinstance(preset.get("values"), dict):
        without_removed_fields(preset["values"], f"{where}: its preset")
    name = metadata.get("policy_class")
    if not isinstance(name, str) or name not in _POLICY_CLASSES:
        raise ValueError(f"{where}: unknown policy class {_short(name)} (known: {', '.join(_POLICY_CLASSES)})")
    observation_space = _decode_box(metadata.get("observation_space"), "observation space", where)
    action_space = _decode_box(metadata.get("action_space"), "action space", where)
    if not isinstance(metadata.get("policy_kwargs"), dict):
        raise ValueError(f"{where}: its description has no policy_kwargs")
    policy_kwargs = _decode_policy_kwargs(metadata["policy_kwargs"], where)
    try:
        policy = _POLICY_CLASSES[name](observation_space, action_space, lambda _: 0.0, **policy_kwargs)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: the policy it describes cannot be built: {exc}") from exc
    layout = metadata.get("layout") or {}
    built = policy.actor.layout
    for key in ("n_agents", "local_obs_dim", "state_dim", "agent_action_dim"):
        if layout.get(key) != getattr(built, key):
            raise ValueError(f"{where}: its layout says {key}={layout.get(key)!r}, its policy has {getattr(built, key)}")
    return policy


def _load_parts(policy, state: Mapping[str, th.Tensor], where: str = "snapshot") -> None:
    """Load a (possibly partial) policy state dict; targets missing from it copy their networks."""
    expected = policy.state_dict()
    unexpected = sorted(set(state) - set(expected))
    if unexpected:
        raise ValueError(f"{where} holds parameters its policy does not have: {', '.join(unexpected[:3])}")
    present = {k.split(".")[0] for k in state}
    if "actor" not in present:
        raise ValueError(f"{where} holds no actor parameters")
    for part in present:
        missing = sorted(k for k in expected if k.split(".")[0] == part and k not in state)
        if missing:
            raise ValueError(f"{where} lacks {part} parameters: {', '.join(missing[:3])}")
    for key, tensor in state.items():
        if tuple(tensor.shape) != tuple(expected[key].shape) or tensor.dtype != expected[key].dtype:
            raise ValueError(f"{where}: parameter {key} is {tensor.dtype} {tuple(tensor.shape)}, its policy needs "
                             f"{expected[key].dtype} {tuple(expected[key].shape)}")
    policy.load_state_dict(state, strict=False)
    for net, copy in (("actor", "actor_target"), ("critic", "critic_target")):
        if net in present and copy not in present and hasattr(policy, copy):
            getattr(policy, copy).load_state_dict(getattr(policy, net).state_dict())


@dataclasses.dataclass(frozen=True)
class SnapshotInfo:
    """A snapshot's description (its JSON header), as :func:`read_info` reads it."""

    path: Path
    """The file."""
    metadata: Mapping[str, Any]
    """The JSON description, as stored (see the module docstring)."""
    trusted_zip: bool = False
    """Read from an older SB3 ``.zip`` with ``trust=True`` (no content hash to check)."""

    @property
    def team(self) -> str | None:
        return self.metadata.get("team")

    @property
    def round(self) -> int | None:
        return self.metadata.get("round")

    @property
    def algorithm(self) -> str | None:
        return self.metadata.get("algorithm")

    @property
    def preset(self) -> dict[str, Any] | None:
        return self.metadata.get("preset")

    @property
    def env_config(self) -> dict[str, Any] | None:
        """The scenario values it was trained in (a :meth:`envs.config.UAVConfig.to_dict`), or None."""
        return self.metadata.get("env_config")

    @property
    def scenario(self) -> str:
        return self.metadata.get("scenario") or DEFAULT_SCENARIO

    @property
    def layout(self) -> dict[str, int]:
        return dict(self.metadata.get("layout") or {})

    def check_fits(self, env: Any) -> None:
        """Refuse an env this snapshot cannot play in.

        :param env: a :class:`~selfplay.teamview.team_env.TeamEnv` (or anything with its ``observation_space``,
            ``action_space`` and, where it has them, ``n_agents``, ``local_obs_dim``, ``parallel_env.metadata``
            with ``name`` / ``revision``, ``scenario``).
        :raises ValueError: naming what differs: env id or revision, scenario, observation size, team layout,
            action size.
        """
        where = f"snapshot {str(self.path)!r}"
        recorded_env = self.metadata.get("env") or {}
        env_meta = getattr(getattr(env, "parallel_env", None), "metadata", None) or {}
        for key, env_key in (("id", "name"), ("revision", "revision")):
            if recorded_env.get("id") is not None and env_key in env_meta and recorded_env.get(key) != env_meta[env_key]:
                raise ValueError(f"{where} was trained on env {recorded_env.get('id')!r} revision "
                                 f"{recorded_env.get('revision')!r}; this env is {env_meta.get('name')!r} revision "
                                 f"{env_meta.get('revision')!r}")
        env_scenario = getattr(env, "scenario", None)
        if isinstance(env_scenario, str) and env_scenario != self.scenario:
            raise ValueError(f"{where} was trained in scenario {self.scenario!r}, this env runs {env_scenario!r}")
        obs = tuple(self.metadata["observation_space"]["shape"])
        if obs != tuple(env.observation_space.shape):
            raise ValueError(f"{where} expects observations of shape {obs}, the env gives "
                             f"{tuple(env.observation_space.shape)}")
        for key in ("n_agents", "local_obs_dim"):
            if hasattr(env, key) and self.layout.get(key) != getattr(env, key):
                raise ValueError(f"{where} has team layout n_agents={self.layout.get('n_agents')}, local_obs_dim="
                                 f"{self.layout.get('local_obs_dim')}; the env's is n_agents="
                                 f"{getattr(env, 'n_agents', '?')}, local_obs_dim={getattr(env, 'local_obs_dim', '?')}")
        action = tuple(self.metadata["action_space"]["shape"])
        if action != tuple(env.action_space.shape):
            raise ValueError(f"{where} acts with shape {action}, the env needs {tuple(env.action_space.shape)}")


def read_info(path: str | Path, *, trust: bool = False) -> SnapshotInfo:
    """The description of a snapshot, checked against its content hash (tensors are read to check it).

    :param trust: also read an older SB3 ``.zip`` (this unpickles it: only for files you trust).
    :raises ValueError: for a missing, truncated, changed or foreign file, or a ``.zip`` without ``trust``.
    """
    path = _check_file(path)
    if _is_zip(path):
        if not trust:
            raise ValueError(f"{str(path)!r} is refused: {_ZIP_ADVICE}")
        return _zip_snapshot(path)[2]
    metadata, _ = _read(path)
    return SnapshotInfo(path, metadata)


def load_policy_and_info(path: str | Path, device: str = "cpu", *, trust: bool = False) -> tuple[CentralCriticTD3Policy, SnapshotInfo]:
    path = _check_file(path)
    if _is_zip(path):
        if not trust:
            raise ValueError(f"{str(path)!r} is refused: {_ZIP_ADVICE}")
        policy, _, info = _zip_snapshot(path, device)
        return policy, info
    metadata, tensors = _read(path)
    where = f"snapshot {str(path)!r}"
    policy = _build_policy(metadata, where)
    _load_parts(policy, tensors, where)
    policy.to(device)
    policy.set_training_mode(False)
    return policy, SnapshotInfo(path, metadata)


def load_policy(path: str | Path, device: str = "cpu", *, trust: bool = False) -> CentralCriticTD3Policy:
    """Rebuild a snapshot's SB3 policy, in eval mode. No pickle is read.

    :param trust: also load an older SB3 ``.zip`` (this unpickles it, which can run code: only for files you
        trust; :func:`export_zip` converts one for good).
    :raises ValueError: for a missing, truncated, changed or foreign file, or a ``.zip`` without ``trust``.
    """
    return load_policy_and_info(path, device, trust=trust)[0]


def load_model(path: str | Path, env=None, device: str = "cpu", *, trust: bool = False):
    """Rebuild a full SB3 model from a snapshot: same hyper-parameters and policy weights, fresh optimizers
    and an empty replay buffer. Full checkpoints (``model.save``) load with SB3's own ``TD3.load``.

    :param env: the env it will train in (its spaces must be the snapshot's); ``None`` for none.
    :param trust: also load an older SB3 ``.zip`` (unpickles it).
    :raises ValueError: as :func:`load_policy`, or when the snapshot does not record its algorithm or the env's
        spaces differ from the snapshot's.
    """
    path = _check_file(path)
    if _is_zip(path):
        if not trust:
            raise ValueError(f"{str(path)!r} is refused: {_ZIP_ADVICE}")
        return _load_zip_model(path, env, device)
    metadata, tensors = _read(path)
    where = f"snapshot {str(path)!r}"
    algorithm = metadata.get("algorithm")
    kwargs = metadata.get("algorithm_kwargs")
    if algorithm == "PPO":
        raise ValueError(f"{where} holds the actor of a PPO-trained (mappo) policy, not a trainable model; play it "
                         "with load_policy")
    if algorithm not in ALGORITHMS or not isinstance(kwargs, dict):
        raise ValueError(f"{where} does not record its algorithm (exported from a plain SB3 file?); load its "
                         "policy with load_policy")
    kwargs = dict(kwargs)
    noise = kwargs.pop("action_noise", None)
    if noise is not None:
        if noise.get("type") != "normal":
            raise ValueError(f"{where}: action noise {noise.get('class', noise.get('type'))!r} cannot be rebuilt")
        kwargs["action_noise"] = NormalActionNoise(np.asarray(noise["mean"], dtype=np.float64),
                                                   np.asarray(noise["sigma"], dtype=np.float64))
    if isinstance(kwargs.get("train_freq"), builtins.list):
        kwargs["train_freq"] = tuple(kwargs["train_freq"])
    policy = _build_policy(metadata, where)  # checks the description before SB3 sees it
    if env is not None:
        info = SnapshotInfo(path, metadata)
        for name, space in (("observation_space", env.observation_space), ("action_space", env.action_space)):
            if tuple(space.shape) != tuple(metadata[name]["shape"]):
                raise ValueError(f"{where}: its {name} has shape {tuple(metadata[name]['shape'])}, the env's "
                                 f"{tuple(space.shape)}")
        if hasattr(env, "parallel_env"):
            info.check_fits(env)
    # built in two steps, so that without an env the snapshot's spaces are set before the networks are built
    model = sb3_adapter.construct_without_setup(
        ALGORITHMS[algorithm], policy=CentralCriticTD3Policy, env=env, device=device,
        policy_kwargs=_decode_policy_kwargs(metadata["policy_kwargs"], where), **kwargs)
    if env is None:
        model.observation_space, model.action_space, model.n_envs = policy.observation_space, policy.action_space, 1
    sb3_adapter.setup_model(model)
    _load_parts(model.policy, tensors, where)
    return model


# ---------------------------------------------------------------------------------------------- older .zip files
def _zip_contents(path: Path, device: str = "cpu") -> tuple[dict[str, Any], dict[str, Any]]:
    """(data, params) of an SB3 zip. This unpickles: callers have been told to trust the file."""
    from stable_baselines3.common.save_util import load_from_zip_file

    try:
        data, params, _ = load_from_zip_file(path, device=device)
    except Exception as exc:  # a damaged zip or a payload that fails: one clear message
        raise ValueError(f"{str(path)!r} cannot be read as an SB3 .zip: {exc}") from exc
    if data is None or "policy" not in params:
        raise ValueError(f"{str(path)!r} is not a policy snapshot (no policy parameters)")
    return data, params


def _team_and_round(path: Path) -> tuple[str | None, int | None]:
    match = _ROUND_NAME.match(path.stem)
    team = path.parent.name if path.parent.name in ("red", "blue") else None
    return team, (int(match.group(1)) if match else None)


def _zip_snapshot(path: Path, device: str = "cpu", preset: Any = None, env_config: Any = None
                  ) -> tuple[CentralCriticTD3Policy, dict[str, th.Tensor], SnapshotInfo]:
    """Policy, its tensors and a description of an older SB3 zip (trusted: it is unpickled)."""
    data, params = _zip_contents(path, device)
    where = f"snapshot {str(path)!r}"
    policy_class = data.get("policy_class")
    if policy_class is not CentralCriticTD3Policy:
        raise ValueError(f"{where} holds a {getattr(policy_class, '__name__', policy_class)!r} policy; only "
                         "CentralCriticTD3Policy snapshots are supported")
    policy_kwargs = dict(data.get("policy_kwargs", {}))
    policy_kwargs.pop("device", None)
    try:
        policy = CentralCriticTD3Policy(data["observation_space"], data["action_space"], lambda _: 0.0,
                                        **policy_kwargs)
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{where}: its policy cannot be rebuilt: {exc}") from exc
    state = params["policy"]
    _load_parts(policy, state, where)
    policy.to(device)
    policy.set_training_mode(False)
    algorithm = data.get(_ALGO_KEY)
    parts = tuple(p for p in SNAPSHOT_PARTS if any(k.split(".")[0] == p for k in state))
    team, round_index = _team_and_round(path)
    metadata = _describe(policy, policy_kwargs, algorithm, _algorithm_kwargs(algorithm, data), parts, preset,
                         env_config, None, team, round_index)
    return policy, {k: v.detach().cpu() for k, v in state.items()}, SnapshotInfo(path, metadata, trusted_zip=True)


def _load_zip_model(path: Path, env, device: str):
    data, params = _zip_contents(path, device)
    name = data.pop(_ALGO_KEY, None)
    if name not in ALGORITHMS:
        raise ValueError(f"{str(path)!r} is not a snapshot written by save_snapshot")
    # what SB3's BaseAlgorithm.load does, which would also demand every network (a league zip holds the actor only)
    model = sb3_adapter.construct_without_setup(ALGORITHMS[name], policy=data["policy_class"], env=env, device=device)
    if env is not None:
        data.pop("n_envs", None)
    sb3_adapter.restore_saved_attributes(model, data)
    if env is not None:
        model.set_env(env)  # wraps it, checks its spaces against the file's, and resets it before training
    sb3_adapter.setup_model(model)
    _load_parts(model.policy, params["policy"], f"snapshot {str(path)!r}")
    return model


def _run_config(run_dir: Path | None) -> dict[str, Any]:
    if run_dir is None or not (run_dir / "config.json").is_file():
        return {}
    try:
        config = json.loads((run_dir / "config.json").read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"{str(run_dir / 'config.json')!r} is unreadable: {exc}") from exc
    return config if isinstance(config, dict) else {}


def _run_dir_of(path: Path) -> Path | None:
    """RUN for RUN/snapshots/<team>/round_XXX.*, if RUN holds a config.json."""
    parents = path.resolve().parents
    if len(parents) >= 3 and parents[1].name == "snapshots" and (parents[2] / "config.json").is_file():
        return parents[2]
    return None


def export_zip(path: str | Path, out: str | Path | None = None, *, trust: bool = False,
               run_config: Mapping[str, Any] | None = None) -> Path:
    """Convert an older SB3 ``.zip`` snapshot to a ``.safetensors`` one beside it (or at ``out``).

    This **unpickles** the zip, which runs any code stored in it: ``trust=True`` says you trust its source.
    The zip is kept. The preset and scenario come from ``run_config`` (a league run's ``config.json``;
    default: the run the zip lies in, ``RUN/snapshots/<team>/round_XXX.zip``, if any).

    :returns: the file written.
    :raises ValueError: without ``trust``, for a file that is not an SB3 policy zip, or when ``out`` exists.
    """
    path = _check_file(path)
    if not trust:
        raise ValueError(f"exporting {str(path)!r} unpickles it, which runs any code stored in it: pass trust=True "
                         "(--trust) only for a file from a source you trust")
    if not _is_zip(path):
        raise ValueError(f"{str(path)!r} is not an SB3 .zip file")
    out = Path(out) if out is not None else path.with_suffix(SUFFIX)
    if out.exists():
        raise ValueError(f"{str(out)!r} already exists; it is kept")
    config = dict(run_config) if run_config is not None else _run_config(_run_dir_of(path))
    preset = None
    if isinstance(config.get("preset_resolved"), dict):
        preset = {"name": config.get("algo"), "values": config["preset_resolved"]}
    _, tensors, info = _zip_snapshot(path, preset=preset, env_config=config.get("env_resolved"))
    _write(out, dict(info.metadata), tensors)
    return out


def export_run(run_dir: str | Path, *, trust: bool = False) -> tuple[builtins.list[Path], builtins.list[Path]]:
    """Export every ``snapshots/<team>/round_XXX.zip`` of a run directory (see :func:`export_zip`).

    :returns: (files written, zips skipped because their ``.safetensors`` already exists).
    :raises ValueError: without ``trust``, or when the run holds no ``.zip`` snapshot.
    """
    run_dir = Path(run_dir)
    zips = sorted((run_dir / "snapshots").glob(f"*/round_*{LEGACY_SUFFIX}"))
    if not zips:
        raise ValueError(f"{str(run_dir)!r} holds no snapshots/<team>/round_XXX.zip to export")
    if not trust:
        export_zip(zips[0], trust=False)  # raises the refusal
    config = _run_config(run_dir)
    written, skipped = [], []
    for path in zips:
        if path.with_suffix(SUFFIX).exists():
            skipped.append(path)
            continue
        written.append(export_zip(path, trust=True, run_config=config))
    return written, skipped


# ---------------------------------------------------------------------------------------------- run directories
@dataclasses.dataclass(frozen=True)
class SnapshotEntry:
    """One snapshot of a run directory."""

    team: str
    round: int
    path: Path


def snapshot_path(run_dir: str | Path, team: str, round_index: int) -> Path:
    """``RUN/snapshots/<team>/round_XXX.safetensors``: where the league writes round ``round_index``."""
    return Path(run_dir) / "snapshots" / team / f"round_{round_index:03d}{SUFFIX}"


def _entries(run_dir: Path, suffix: str) -> Iterator[SnapshotEntry]:
    for team_dir in sorted((run_dir / "snapshots").iterdir()):
        if not team_dir.is_dir():
            continue
        for file in sorted(team_dir.glob(f"round_*{suffix}")):
            match = _ROUND_NAME.match(file.stem)
            if match:
                yield SnapshotEntry(team_dir.name, int(match.group(1)), file)


def list_snapshots(run_dir: str | Path) -> builtins.list[SnapshotEntry]:
    """Every ``.safetensors`` snapshot of a league run directory, by team then round (``team``, ``round``,
    ``path``). Nothing is opened.

    :raises ValueError: if ``run_dir`` has no ``snapshots/`` folder, or holds only older ``.zip`` snapshots
        (the message says how to export them).
    """
    run_dir = Path(run_dir)
    if not (run_dir / "snapshots").is_dir():
        raise ValueError(f"{str(run_dir)!r} is not a league run directory (no snapshots/ folder)")
    entries = [*_entries(run_dir, SUFFIX)]
    if not entries and any(True for _ in _entries(run_dir, LEGACY_SUFFIX)):
        raise ValueError(f"{str(run_dir)!r} holds only older .zip snapshots, which unpickle when loaded; if you trust "
                         f"their source, convert them with `python -m selfplay.teamview.snapshots export "
                         f"{run_dir} --trust`")
    return entries


list = list_snapshots  # noqa: A001  (the notebook API's short name; builtins.list is used inside this module)


def policy_parameters(policy) -> dict[str, th.Tensor]:
    """A detached copy of every tensor in a policy's state dict (for exact comparisons)."""
    return {k: v.detach().clone().cpu() for k, v in policy.state_dict().items()}


# ---------------------------------------------------------------------------------------------- CLI
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m selfplay.teamview.snapshots",
        description="Policy snapshots: list a run's, or convert older SB3 .zip snapshots to .safetensors.")
    commands = parser.add_subparsers(dest="command", required=True)
    export = commands.add_parser(
        "export", help="convert older .zip snapshots (a file, or every one of a run directory) to .safetensors",
        description="Convert older SB3 .zip snapshots to .safetensors beside them (the zips are kept). This "
                    "UNPICKLES the zips, which runs any code stored in them: it needs --trust.")
    export.add_argument("path", metavar="PATH.zip|RUN_DIR", help="a .zip snapshot, or a league run directory")
    export.add_argument("--trust", action="store_true",
                        help="I trust the source of these files: unpickling them may run their code")
    listing = commands.add_parser("list", help="the .safetensors snapshots of a run directory")
    listing.add_argument("run_dir", metavar="RUN_DIR")
    return parser


def main(argv: builtins.list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.command == "list":
            for entry in list_snapshots(args.run_dir):
                print(f"{entry.team}\t{entry.round}\t{entry.path}")
            return 0
        path = Path(args.path)
        if not path.exists():
            raise ValueError(f"{str(path)!r} does not exist")
        if not args.trust:
            raise ValueError(f"export unpickles the .zip snapshots of {str(path)!r}, which runs any code stored in "
                             "them; pass --trust only for files from a source you trust")
        if path.is_dir():
            written, skipped = export_run(path, trust=True)
        else:
            written, skipped = [export_zip(path, trust=True)], []
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for file in written:
        print(f"wrote {file}")
    for file in skipped:
        print(f"kept {file.with_suffix(SUFFIX)} (exists; {file.name} not exported again)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
