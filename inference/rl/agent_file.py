"""Saved agents as data: a JSON description and a tensor file, loaded without running code.

An agent file is a zip of two members, the same for every learner (the SB3 ones and MAML):

- ``agent.json``: ``format`` ("howwhy-agent"), ``format_version``, ``algorithm``, the
  ``observation_space`` and ``action_space``, the full ``hyperparameters`` (`Hyperparameters`
  as JSON), ``settings`` (what acting needs beyond the weights: DQN's ``exploration_rate``),
  ``versions`` (howwhy, torch, stable-baselines3, ...) and ``run`` (free-form: which run made it);
- ``weights.pt``: the policy's state dict, written by ``torch.save`` and read back with
  ``torch.load(..., weights_only=True)``, which admits tensors and plain containers only.

Loading rebuilds the learner from the description (`make_agent`, or `mlp_policy` for MAML, with
the recorded hyper-parameters on an env that only carries the recorded spaces) and copies the
weights in once every tensor's name and shape matches. Nothing in the file is unpickled, so a
shared agent file cannot run code. SB3's own ``.zip`` holds cloudpickle: `read_sb3_zip` reads one
only for a caller that trusts it, to convert it into this format.
"""

from __future__ import annotations

import io
import json
import math
import zipfile
from dataclasses import asdict, dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from howwhy.inference.rl.names import ALGORITHMS

FORMAT = "howwhy-agent"
FORMAT_VERSION = 1
DESCRIPTION = "agent.json"
WEIGHTS = "weights.pt"
MAX_DESCRIPTION_BYTES = 1 << 20  # a description is a few kB; refuse to inflate more
REQUIRED = ("algorithm", "observation_space", "action_space", "hyperparameters", "settings")
_SB3_MEMBERS = ("data", "policy.pth", "howwhy.json")  # SB3's zip, and the note runs added


def one_line(error: BaseException) -> str:
    """Put an exception's message on one line (SB3's and torch's can span several).

    Parameters
    ----------
    error : BaseException
        The exception.

    Returns
    -------
    str
        Its message, whitespace runs joined by single spaces.
    """
    return " ".join(str(error).split())


class AgentFileError(ValueError):
    """An agent file that cannot be loaded: the message names the file and the key."""


@dataclass
class LoadedAgent:
    """A learner rebuilt from an agent file.

    Attributes
    ----------
    algorithm : str
        The learner's algorithm.
    policy : Any
        The SB3 model, or MAML's network.
    observation_space : gymnasium.Space
        The observation space.
    action_space : gymnasium.Space
        The action space.
    description : dict
        The file's checked description.
    """

    algorithm: str
    policy: Any
    observation_space: gym.Space
    action_space: gym.Space
    description: dict


def file_kind(path) -> str | None:
    """Tell what kind of file ``path`` is, without unpickling anything.

    Parameters
    ----------
    path : str or pathlib.Path
        The file.

    Returns
    -------
    str or None
        "howwhy-agent", "sb3-zip" (pickles inside), "torch" (a ``torch.save`` zip) or None.
    """
    if not zipfile.is_zipfile(path):
        return None
    with zipfile.ZipFile(path) as archive:
        names = archive.namelist()
    if DESCRIPTION in names:
        return FORMAT
    if any(name in names for name in _SB3_MEMBERS):
        return "sb3-zip"
    if any(name.endswith("/data.pkl") for name in names):
        return "torch"
    return None


# ---- writing


def space_description(space: gym.Space) -> dict:
    """Describe a gymnasium space as JSON (Discrete, MultiBinary, MultiDiscrete, Box).

    Parameters
    ----------
    space : gymnasium.Space
        The space.

    Returns
    -------
    dict
        Its ``type`` and sizes (a Box's unbounded sides as the strings "inf" / "-inf").

    Raises
    ------
    ValueError
        For any other kind of space.
    """
    if isinstance(space, gym.spaces.Discrete):
        return {"type": "Discrete", "n": int(space.n), "start": int(space.start)}
    if isinstance(space, gym.spaces.MultiBinary):
        return {"type": "MultiBinary", "n": np.asarray(space.n).tolist()}
    if isinstance(space, gym.spaces.MultiDiscrete):
        return {"type": "MultiDiscrete", "nvec": space.nvec.tolist()}
    if isinstance(space, gym.spaces.Box):
        # JSON has no infinities: unbounded sides are the strings "inf" / "-inf"
        def bounds(array):
            return [x if math.isfinite(x) else str(x) for x in array.astype(float).ravel()]

        return {
            "type": "Box",
            "shape": list(space.shape),
            "dtype": str(space.dtype),
            "low": bounds(space.low),
            "high": bounds(space.high),
        }
    raise ValueError(f"agent file: cannot describe a {type(space).__name__} space")


def _versions() -> dict:
    found = {}
    for package in ("howwhy", "torch", "stable-baselines3", "sb3-contrib", "gymnasium"):
        try:
            found[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            continue
    return found


def hyperparameters_json(h) -> dict:
    """Describe `Hyperparameters` as JSON.

    Parameters
    ----------
    h : Hyperparameters
        The hyper-parameters.

    Returns
    -------
    dict
        Their fields.

    Raises
    ------
    ValueError
        For a value JSON cannot hold (a Python schedule).
    """
    described = asdict(h)
    try:
        json.dumps(described, allow_nan=False)
    except (TypeError, ValueError) as error:
        raise ValueError(
            f"agent file: hyper-parameters cannot be written as JSON ({error})"
        ) from None
    return described


def agent_file_bytes(
    algorithm: str,
    observation_space: gym.Space,
    action_space: gym.Space,
    hyperparameters,
    state_dict: dict,
    settings: dict | None = None,
    run: dict | None = None,
) -> bytes:
    """Write the agent file of a learner: its description and its policy's ``state_dict``.

    Parameters
    ----------
    algorithm : str
        The learner's algorithm.
    observation_space : gymnasium.Space
        The observation space.
    action_space : gymnasium.Space
        The action space.
    hyperparameters : Hyperparameters
        The learner's hyper-parameters.
    state_dict : dict
        The policy's tensors by name.
    settings : dict, optional
        The learner's settings beyond the hyper-parameters.
    run : dict, optional
        Where the agent was trained (study, seed, ...).

    Returns
    -------
    bytes
        The zip: the JSON description and the weights.

    Raises
    ------
    ValueError
        When a space or a hyper-parameter cannot be described as JSON.
    """
    # torch: 0.9 s; `howwhy rl --help` imports this module (through studies.openlock.rl)
    import torch

    description = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "algorithm": algorithm,
        "observation_space": space_description(observation_space),
        "action_space": space_description(action_space),
        "hyperparameters": hyperparameters_json(hyperparameters),
        "settings": settings or {},
        "versions": _versions(),
        "run": run or {},
    }
    weights = io.BytesIO()
    torch.save({name: tensor.detach().cpu() for name, tensor in state_dict.items()}, weights)
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr(DESCRIPTION, json.dumps(description, indent=1, allow_nan=False))
        archive.writestr(WEIGHTS, weights.getvalue())
    return buffer.getvalue()


def sb3_agent_file(model, algorithm: str, hyperparameters, run: dict | None = None) -> bytes:
    """Write the agent file of an SB3 model built by `make_agent`.

    Networks only: no optimiser state, no replay buffer.

    Parameters
    ----------
    model : stable_baselines3.common.base_class.BaseAlgorithm
        The model.
    algorithm : str
        Its algorithm.
    hyperparameters : Hyperparameters
        Its hyper-parameters.
    run : dict, optional
        Where it was trained.

    Returns
    -------
    bytes
        The agent file.
    """
    return agent_file_bytes(
        algorithm,
        model.observation_space,
        model.action_space,
        hyperparameters,
        model.policy.state_dict(),
        _sb3_settings(algorithm, vars(model)),
        run,
    )


def _sb3_settings(algorithm: str, attributes: dict) -> dict:
    if not algorithm.startswith("dqn"):
        return {}
    # acting is epsilon-greedy with the epsilon reached; a missing one fails the load's check
    rate = attributes.get("exploration_rate")
    return {"exploration_rate": float(rate) if isinstance(rate, (int, float)) else None}


# ---- reading


class _Reader:
    """Checks of one file's description, every error naming the file and the key."""

    def __init__(self, name: str):
        self.name = name

    def fail(self, where: str, detail: str) -> AgentFileError:
        return AgentFileError(f"{self.name}: {where}: {detail}")

    def key(self, key: str, detail: str) -> AgentFileError:
        return self.fail(f"{DESCRIPTION} key {key!r}", detail)

    def integer(self, value, key: str, low: int = 0) -> int:
        if not (isinstance(value, int) and not isinstance(value, bool) and value >= low):
            raise self.key(key, f"{value!r} is not a whole number >= {low}")
        return value

    def integers(self, value, key: str, low: int = 1) -> list[int]:
        if not (isinstance(value, list) and value):
            raise self.key(key, f"{value!r} is not a non-empty list of whole numbers")
        return [self.integer(item, key, low) for item in value]

    def space(self, described, key: str) -> gym.Space:
        if not isinstance(described, dict):
            raise self.key(key, f"{described!r} is not a JSON object")
        kind = described.get("type")
        fields = {"Discrete": ("n",), "MultiBinary": ("n",), "MultiDiscrete": ("nvec",),
                  "Box": ("shape", "dtype", "low", "high")}  # fmt: skip
        if kind not in fields:
            raise self.key(f"{key}.type", f"{kind!r} is not one of {', '.join(fields)}")
        for field in fields[kind]:
            if field not in described:
                raise self.key(f"{key}.{field}", "missing")
        if kind == "Discrete":
            start = self.integer(described.get("start", 0), f"{key}.start", low=-(2**62))
            return gym.spaces.Discrete(self.integer(described["n"], f"{key}.n", 1), start=start)
        if kind == "MultiBinary":
            n = described["n"]
            check = self.integers if isinstance(n, list) else self.integer
            return gym.spaces.MultiBinary(check(n, f"{key}.n", 1))
        if kind == "MultiDiscrete":
            return gym.spaces.MultiDiscrete(self.integers(described["nvec"], f"{key}.nvec"))
        shape = self.integers(described["shape"], f"{key}.shape")
        if described["dtype"] not in ("float16", "float32", "float64", "int8", "int16",
                                      "int32", "int64", "uint8"):  # fmt: skip
            raise self.key(f"{key}.dtype", f"{described['dtype']!r} is not a numeric dtype")
        bounds = []
        for side in ("low", "high"):
            values = described[side]
            ok = isinstance(values, list) and len(values) == math.prod(shape)
            if ok:
                try:
                    values = np.array([float(v) for v in values]).reshape(shape)
                except (TypeError, ValueError):
                    ok = False
            if not ok or np.isnan(values).any():
                raise self.key(f"{key}.{side}", f"not a list of {math.prod(shape)} numbers")
            bounds.append(values)
        try:
            return gym.spaces.Box(*bounds, shape=tuple(shape), dtype=described["dtype"])
        except ValueError as error:
            raise self.key(key, str(error)) from None


def read_agent_file(source, name: str | None = None) -> tuple[dict, dict]:
    """Read an agent file's description and state dict, both checked for shape.

    Nothing is unpickled (``weights_only=True``).

    Parameters
    ----------
    source : str or pathlib.Path or bytes
        The file, or its bytes.
    name : str, optional
        What to call it in messages; None: the path.

    Returns
    -------
    description : dict
        The checked JSON description.
    state_dict : dict
        The weights by name.

    Raises
    ------
    AgentFileError
        Naming the file and the key, when the file is not a readable agent file.
    """
    import torch  # 0.9 s (see agent_file_bytes)

    name = str(source if name is None else name)
    reader = _Reader(name)
    opened = io.BytesIO(source) if isinstance(source, bytes) else source
    try:
        with zipfile.ZipFile(opened) as archive:
            members = {info.filename: info for info in archive.infolist()}
            for member in (DESCRIPTION, WEIGHTS):
                if member not in members:
                    raise reader.fail(member, "missing from the agent file")
            if members[DESCRIPTION].file_size > MAX_DESCRIPTION_BYTES:
                raise reader.fail(DESCRIPTION, f"larger than {MAX_DESCRIPTION_BYTES} bytes")
            text = archive.read(DESCRIPTION)
            weights = archive.read(WEIGHTS)
    except (zipfile.BadZipFile, OSError, EOFError) as error:
        raise reader.fail("zip", f"not a readable agent file ({error})") from None
    try:
        description = json.loads(text)
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise reader.fail(DESCRIPTION, f"not JSON ({error})") from None
    if not isinstance(description, dict):
        raise reader.fail(DESCRIPTION, "not a JSON object")
    if description.get("format") != FORMAT:
        raise reader.key("format", f"{description.get('format')!r} is not {FORMAT!r}")
    version = description.get("format_version")
    if version != FORMAT_VERSION:
        raise reader.key(
            "format_version",
            f"{version!r}: this howwhy reads version {FORMAT_VERSION} (a newer file needs a "
            "newer howwhy)",
        )
    for key in REQUIRED:
        if key not in description:
            raise reader.key(key, "missing")
    if description["algorithm"] not in ALGORITHMS:
        raise reader.key(
            "algorithm", f"{description['algorithm']!r} is not one of {', '.join(ALGORITHMS)}"
        )
    for key in ("hyperparameters", "settings"):
        if not isinstance(description[key], dict):
            raise reader.key(key, f"{description[key]!r} is not a JSON object")
    try:
        state = torch.load(io.BytesIO(weights), map_location="cpu", weights_only=True)
    except Exception as error:  # torch raises many types for bytes that are not its own
        raise reader.fail(WEIGHTS, f"not a weights-only torch file ({one_line(error)})") from None
    if not (
        isinstance(state, dict)
        and all(isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in state.items())
    ):
        raise reader.fail(WEIGHTS, "not a mapping of tensor names to tensors")
    return description, state


def load_agent_file(source, name: str | None = None) -> LoadedAgent:
    """Rebuild and load the learner of an agent file (the module docstring says how).

    Parameters
    ----------
    source : str or pathlib.Path or bytes
        The file, or its bytes.
    name : str, optional
        What to call it in messages; None: the path.

    Returns
    -------
    LoadedAgent
        The learner.

    Raises
    ------
    AgentFileError
        Naming the file and the key, when the file cannot be loaded.
    """
    # the learners (SB3, torch): 1 s (see agent_file_bytes)
    from howwhy.inference.rl.agents import Hyperparameters

    name = str(source if name is None else name)
    description, state = read_agent_file(source, name)
    reader = _Reader(name)
    observation_space = reader.space(description["observation_space"], "observation_space")
    action_space = reader.space(description["action_space"], "action_space")
    if not isinstance(action_space, gym.spaces.Discrete):
        raise reader.key("action_space", "the learners act in a Discrete space only")
    try:
        h = Hyperparameters().with_overrides(**description["hyperparameters"])
    except (TypeError, ValueError) as error:
        raise reader.key("hyperparameters", str(error)) from None
    algorithm = description["algorithm"]
    settings = description["settings"]
    try:
        if algorithm == "maml":
            from howwhy.inference.rl.maml import mlp_policy

            policy = mlp_policy(
                gym.spaces.flatdim(observation_space), int(action_space.n), h.hidden
            )
            module = policy
        else:
            from howwhy.inference.rl.agents import make_agent

            policy = make_agent(algorithm, _SpacesOnly(observation_space, action_space), 0, h)
            module = policy.policy
    except (AssertionError, TypeError, ValueError) as error:
        raise reader.key(
            "hyperparameters", f"{algorithm} cannot be built ({one_line(error)})"
        ) from None
    _check_tensors(reader, module.state_dict(), state, algorithm)
    module.load_state_dict(state)
    if algorithm.startswith("dqn"):
        rate = settings.get("exploration_rate")
        if not (isinstance(rate, (int, float)) and not isinstance(rate, bool) and 0 <= rate <= 1):
            raise reader.key("settings.exploration_rate", f"{rate!r} is not a number in [0, 1]")
        policy.exploration_rate = float(rate)
    return LoadedAgent(algorithm, policy, observation_space, action_space, description)


def _check_tensors(reader: _Reader, expected: dict, found: dict, algorithm: str) -> None:
    for tensor, value in found.items():
        if tensor not in expected:
            raise reader.fail(f"{WEIGHTS} tensor {tensor!r}", f"not a tensor of {algorithm}")
        if tuple(value.shape) != tuple(expected[tensor].shape):
            raise reader.fail(
                f"{WEIGHTS} tensor {tensor!r}",
                f"shape {tuple(value.shape)} where {algorithm} with these hyper-parameters has "
                f"{tuple(expected[tensor].shape)}",
            )
        if value.dtype != expected[tensor].dtype:
            raise reader.fail(
                f"{WEIGHTS} tensor {tensor!r}",
                f"dtype {value.dtype} where {algorithm} has {expected[tensor].dtype}",
            )
    missing = sorted(set(expected) - set(found))
    if missing:
        raise reader.fail(f"{WEIGHTS} tensor {missing[0]!r}", f"missing ({algorithm} needs it)")


class _SpacesOnly(gym.Env):
    """An env that only carries spaces: SB3 builds its networks from them; nothing steps it."""

    def __init__(self, observation_space: gym.Space, action_space: gym.Space):
        self.observation_space = observation_space
        self.action_space = action_space

    def reset(self, *, seed=None, options=None):
        raise RuntimeError("a loaded agent's env only describes its spaces")

    def step(self, action):
        raise RuntimeError("a loaded agent's env only describes its spaces")


# ---- SB3's own zip (pickles)


def read_sb3_zip(path) -> dict:
    """Read the parts of an SB3 ``.zip`` an agent file needs.

    This UNPICKLES the file (SB3 stores spaces and settings with cloudpickle): a crafted file
    runs code here. Call it only on a file the user has said they trust.

    Parameters
    ----------
    path : str or pathlib.Path
        The trusted SB3 zip.

    Returns
    -------
    dict
        ``observation_space``, ``action_space``, ``state_dict`` (the policy's) and
        ``attributes`` (the model's saved attributes).

    Raises
    ------
    AgentFileError
        When the zip is unreadable or lacks a part.
    """
    # SB3: 1 s (see agent_file_bytes)
    from stable_baselines3.common.save_util import load_from_zip_file

    path = Path(path)
    try:
        data, params, _ = load_from_zip_file(path, device="cpu", print_system_info=False)
    except Exception as error:  # SB3's reader fails in many ways on a damaged or foreign file
        raise AgentFileError(
            f"{path}: not a readable SB3 zip ({type(error).__name__}: {one_line(error)})"
        ) from None
    if not isinstance(data, dict):
        raise AgentFileError(f"{path}: data: missing from the SB3 zip")
    for key in ("observation_space", "action_space"):
        if not isinstance(data.get(key), gym.Space):
            raise AgentFileError(f"{path}: data key {key!r}: missing or not a gymnasium space")
    policy = params.get("policy") if isinstance(params, dict) else None
    if not isinstance(policy, dict):
        raise AgentFileError(f"{path}: policy.pth: missing from the SB3 zip")
    return {
        "observation_space": data["observation_space"],
        "action_space": data["action_space"],
        "state_dict": policy,
        "attributes": data,
    }


def sb3_zip_to_agent_file(path, algorithm: str, hyperparameters, run: dict | None = None) -> bytes:
    """Convert a trusted SB3 ``.zip`` to an agent file (see `read_sb3_zip`: this unpickles it).

    Parameters
    ----------
    path : str or pathlib.Path
        The trusted SB3 zip.
    algorithm : str
        The model's algorithm.
    hyperparameters : Hyperparameters
        Its hyper-parameters.
    run : dict, optional
        Where it was trained.

    Returns
    -------
    bytes
        The agent file, checked as any agent file is loaded.

    Raises
    ------
    AgentFileError
        When the zip is unreadable or the converted file does not load.
    """
    parts = read_sb3_zip(path)
    converted = agent_file_bytes(
        algorithm,
        parts["observation_space"],
        parts["action_space"],
        hyperparameters,
        parts["state_dict"],
        _sb3_settings(algorithm, parts["attributes"]),
        run,
    )
    load_agent_file(converted, str(path))  # the same checks as any agent file, before any use
    return converted
