"""The embodied haptic model (section 2.2.1): autoencoder, embodiment mapping, action predictor.

- `Autoencoder` (table 2.1): human post-condition s_h -> 8-d human embedding z_h -> s'_h,
  trained on L_reconstruct = 1/2 (s'_h - s_h)^2 (eq. 2.2).
- `EmbodimentMapping` (table 2.2): robot forces (3) and gripper position (1), each through
  its own Linear to 128 and a ReLU, concatenated (the text's 256-d latent), then Linear to the
  8-d imagined human embedding z_r.
- `ActionPredictor` (table 2.3): z (8) and the current action's one-hot each through a
  Linear to 64 and a ReLU, concatenated (128), then Linear to the next-action logits.
- Training (eq. 2.3, two steps per batch): (i) the autoencoder on eq. 2.2; (ii) mapping and
  predictor jointly on L_planning = L_mapping + beta * L_prediction with L_mapping =
  1/2 (z_r - z_h)^2, z_h the (fixed) embedding of a human post-condition of the same action,
  and L_prediction the cross-entropy of the predicted next action. Table 2.4 defaults.
  L_prediction has the human term (predictor on z_h, human next action) and, when the robot
  samples come with next actions, the term of the forward pass through mapping and predictor
  (predictor on z_r): the text describes both, and only the second lets the prediction loss
  shape the mapping, which is what makes L_planning one loss rather than two.
  ``prediction_loss="human"`` keeps only the human term (the ablation of the mapping path).
- The robot's next-action distribution p(a_{t+1} | f_t, a_t) (eq. 2.1) is
  ``softmax(predictor(mapping(f_t), a_t))``; `HapticModel.next_action_log_probabilities`
  gives its logarithm in float64 straight from the logits (log-softmax), so a sharp model's
  small probabilities stay finite where a float32 softmax would round them to 0 (eq. 2.7 adds
  them to the grammar's log-probabilities).
- Schedule: table 2.4 (lr 5e-5, 150 epochs) by default; with a validation set and
  ``patience`` > 0, training stops once the held-out L_prediction (the terms being trained) has
  not improved for ``patience`` epochs and returns the weights of its best epoch (early
  stopping: the epoch count is chosen on held-out data, never on the robot's success).
  L_mapping is left out of the criterion: its target z_h moves as the autoencoder trains, so
  its value is not comparable from one epoch to the next.

Choices the text leaves open, stated here: inputs are standardised with the training set's mean
and standard deviation (stored in the weights); the embedding is the 8-unit layer before its
ReLU; the current action -1 means "nothing done yet" and is an all-zero one-hot; Adam is the
optimiser; next-action label -1 ("no next action recorded") is left out of L_prediction.
"""

from __future__ import annotations

import io
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

EMBEDDING = 8
# "both": L_prediction over the human path and the robot's path through the mapping (eq. 2.3 as
# one loss); "human": the human path only (the ablation).
PREDICTION_LOSSES = ("both", "human")


@dataclass(frozen=True)
class HapticConfig:
    """Sizes and training settings; defaults are tables 2.1-2.4 (input size 80, 10 actions).

    Attributes
    ----------
    input_size : int
        The human post-condition's size (the glove's features).
    actions : int
        The number of action classes.
    embedding : int
        The size of the shared embedding z.
    mapping_hidden, predictor_hidden : int
        The hidden widths of the embodiment mapping (table 2.2) and the predictor (table 2.3).
    learning_rate, beta, batch_size, epochs
        Table 2.4's Adam learning rate, the weight of L_prediction in eq. 2.3, the batch size
        and the number of epochs.
    action_names : tuple of str
        Names of the action indices (optional).
    prediction_loss : {"both", "human"}
        "both": the human and mapping-path terms of eq. 2.3; "human": the human term only
        (the ablation).
    patience : int
        Early stopping on held-out L_prediction after this many epochs without a better one
        (0: off).
    """

    input_size: int = 80
    actions: int = 10
    embedding: int = EMBEDDING
    mapping_hidden: int = 128
    predictor_hidden: int = 64
    learning_rate: float = 5e-5  # table 2.4
    beta: float = 1.0  # table 2.4
    batch_size: int = 16  # table 2.4
    epochs: int = 150  # table 2.4
    action_names: tuple[str, ...] = ()  # names of the action indices (optional)
    prediction_loss: str = "both"  # "both": human and mapping-path terms of eq. 2.3; "human"
    patience: int = 0  # early stopping on held-out planning loss after this many epochs (0: off)

    def __post_init__(self):
        """Refuse sizes below 1, negative settings and an unknown ``prediction_loss``."""
        object.__setattr__(self, "action_names", tuple(self.action_names))
        if self.action_names and len(self.action_names) != self.actions:
            raise ValueError(
                f"HapticConfig: {len(self.action_names)} action names for {self.actions} actions"
            )
        for name in ("input_size", "actions", "embedding", "batch_size"):
            if getattr(self, name) < 1:
                raise ValueError(f"HapticConfig.{name} must be at least 1")
        if self.epochs < 0 or self.learning_rate <= 0 or self.beta < 0 or self.patience < 0:
            raise ValueError(
                "HapticConfig: epochs >= 0, learning_rate > 0, beta >= 0 and patience >= 0"
            )
        if self.prediction_loss not in PREDICTION_LOSSES:
            raise ValueError(
                f"HapticConfig.prediction_loss {self.prediction_loss!r} not one of "
                f"{', '.join(PREDICTION_LOSSES)}"
            )


class _Standardise(nn.Module):
    def __init__(self, size: int):
        super().__init__()
        self.register_buffer("mean", torch.zeros(size))
        self.register_buffer("scale", torch.ones(size))

    def fit(self, x: torch.Tensor) -> None:
        self.mean.copy_(x.mean(dim=0))
        self.scale.copy_(x.std(dim=0).clamp_min(1e-6))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / self.scale


class Autoencoder(nn.Module):
    """Table 2.1: input -> 64 -> 16 -> 8 -> 16 -> 64 -> input, ReLU between layers."""

    def __init__(self, input_size: int = 80, embedding: int = EMBEDDING):
        super().__init__()
        self.standardise = _Standardise(input_size)
        self.encoder = nn.Sequential(
            nn.Linear(input_size, 64),
            nn.ReLU(),
            nn.Linear(64, 16),
            nn.ReLU(),
            nn.Linear(16, embedding),
        )
        self.decoder = nn.Sequential(
            nn.ReLU(),
            nn.Linear(embedding, 16),
            nn.ReLU(),
            nn.Linear(16, 64),
            nn.ReLU(),
            nn.Linear(64, input_size),
        )

    def encode(self, s_h: torch.Tensor) -> torch.Tensor:
        """Return the embedding z_h of human post-conditions ``s_h`` (n, input_size)."""
        return self.encoder(self.standardise(s_h))

    def forward(self, s_h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Return (reconstruction in standardised units, embedding z_h)."""
        z = self.encode(s_h)
        return self.decoder(z), z

    def reconstruction_loss(self, s_h: torch.Tensor) -> torch.Tensor:
        """Return eq. 2.2, 1/2 (s'_h - s_h)^2, summed over features and averaged over the batch."""
        reconstruction, _ = self(s_h)
        return 0.5 * ((reconstruction - self.standardise(s_h)) ** 2).sum(dim=1).mean()


class EmbodimentMapping(nn.Module):
    """Table 2.2: force (3) and gripper position (1) -> 128 + 128 -> z_r (8)."""

    def __init__(
        self,
        force_size: int = 3,
        position_size: int = 1,
        hidden: int = 128,
        embedding: int = EMBEDDING,
    ):
        super().__init__()
        self.force_size, self.position_size = force_size, position_size
        self.standardise = _Standardise(position_size + force_size)
        self.force = nn.Sequential(nn.Linear(force_size, hidden), nn.ReLU())
        self.position = nn.Sequential(nn.Linear(position_size, hidden), nn.ReLU())
        self.out = nn.Linear(2 * hidden, embedding)

    def forward(self, robot_post: torch.Tensor) -> torch.Tensor:
        """Map robot post-conditions to z_r; ``robot_post`` is (n, 4): [opening, fx, fy, fz]."""
        x = self.standardise(robot_post)
        position, force = x[:, : self.position_size], x[:, self.position_size :]
        return self.out(torch.cat([self.force(force), self.position(position)], dim=1))


class ActionPredictor(nn.Module):
    """Table 2.3: z (8) and current-action one-hot -> 64 + 64 -> next-action logits."""

    def __init__(self, actions: int = 10, embedding: int = EMBEDDING, hidden: int = 64):
        super().__init__()
        self.actions = actions
        self.embedding = nn.Sequential(nn.Linear(embedding, hidden), nn.ReLU())
        self.action = nn.Sequential(nn.Linear(actions, hidden), nn.ReLU())
        self.out = nn.Linear(2 * hidden, actions)

    def one_hot(self, current: torch.Tensor) -> torch.Tensor:
        """Return one-hot rows of action indices; -1 ("nothing done yet") gives an all-zero row."""
        hot = torch.zeros(len(current), self.actions)
        valid = current >= 0
        hot[valid, current[valid]] = 1.0
        return hot

    def forward(self, z: torch.Tensor, current: torch.Tensor) -> torch.Tensor:
        """Return next-action logits from embeddings ``z`` (n, 8) and current actions (n,)."""
        return self.out(torch.cat([self.embedding(z), self.action(self.one_hot(current))], dim=1))


@dataclass
class HapticData:
    """Training arrays for `train_haptic_model`.

    Without keys a robot sample is paired with any human sample of the same action (section
    2.2.1).

    Attributes
    ----------
    human_post : numpy.ndarray
        Human post-conditions, shape (n, input_size).
    human_action, human_next : numpy.ndarray of int
        Each human sample's action and the next action (indices; -1 = none).
    robot_post : numpy.ndarray
        Robot post-conditions [opening, fx, fy, fz], shape (m, 4).
    robot_action : numpy.ndarray of int
        Each robot sample's action.
    human_key, robot_key : numpy.ndarray, optional
        Pairing keys: a robot sample is paired only with human samples of the same action and
        the same key (for example the same step of the same sentence on the same bottle).
    robot_next : numpy.ndarray of int, optional
        The next action after each robot sample (-1 = none): adds the robot path's term.
    """

    human_post: np.ndarray
    human_action: np.ndarray
    human_next: np.ndarray
    robot_post: np.ndarray
    robot_action: np.ndarray
    # Optional pairing keys: a robot sample is paired only with human samples of the same action
    # and the same key (for example the same step of the same sentence on the same bottle).
    human_key: np.ndarray | None = None
    robot_key: np.ndarray | None = None
    # Optional next action after each robot sample (-1 = none): adds the robot path's term.
    robot_next: np.ndarray | None = None

    def check(self, config: HapticConfig) -> None:
        """Refuse arrays of the wrong shape, action indices out of range, non-finite values."""
        n = len(self.human_post)
        if self.human_post.ndim != 2 or self.human_post.shape[1] != config.input_size:
            raise ValueError(
                f"human_post has shape {self.human_post.shape}, expected (n, {config.input_size})"
            )
        if len(self.human_action) != n or len(self.human_next) != n:
            raise ValueError("human_post, human_action and human_next differ in length")
        if self.robot_post.ndim != 2 or self.robot_post.shape[1] != 4:
            raise ValueError(f"robot_post has shape {self.robot_post.shape}, expected (m, 4)")
        if len(self.robot_action) != len(self.robot_post):
            raise ValueError("robot_post and robot_action differ in length")
        if self.robot_next is not None and len(self.robot_next) != len(self.robot_post):
            raise ValueError("robot_post and robot_next differ in length")
        for name in ("human_action", "human_next", "robot_action", "robot_next"):
            values = getattr(self, name)
            if values is None:
                continue
            bad = np.flatnonzero((values < -1) | (values >= config.actions))
            if len(bad):
                raise ValueError(
                    f"{name}[{bad[0]}] = {values[bad[0]]} is not an action index in "
                    f"[-1, {config.actions})"
                )
        for name in ("human_post", "robot_post"):
            if not np.isfinite(getattr(self, name)).all():
                raise ValueError(f"{name} has non-finite values")


class HapticModel(nn.Module):
    """The three networks together, with eq. 2.1 as `next_action_probabilities`."""

    def __init__(self, config: HapticConfig | None = None):
        super().__init__()
        self.config = config or HapticConfig()
        c = self.config
        self.autoencoder = Autoencoder(c.input_size, c.embedding)
        self.mapping = EmbodimentMapping(hidden=c.mapping_hidden, embedding=c.embedding)
        self.predictor = ActionPredictor(c.actions, c.embedding, c.predictor_hidden)

    @torch.no_grad()
    def next_action_log_probabilities(self, robot_post, current) -> np.ndarray:
        """Return log p(a_{t+1} | f_t, a_t) (eq. 2.1) in float64.

        A log-softmax of the logits, finite for every action however sharp the model.

        Parameters
        ----------
        robot_post : array_like
            Robot post-conditions [opening, fx, fy, fz], shape (n, 4) or one (4,).
        current : array_like of int
            The action just executed (-1: none), shape (n,) or one.

        Returns
        -------
        numpy.ndarray
            Shape (n, actions), or (actions,) for one post-condition.
        """
        post = torch.as_tensor(np.atleast_2d(robot_post), dtype=torch.float32)
        current = torch.as_tensor(np.atleast_1d(current), dtype=torch.long)
        logits = self.predictor(self.mapping(post), current).double()
        log_probs = torch.log_softmax(logits, dim=1).numpy()
        return log_probs[0] if np.ndim(robot_post) == 1 else log_probs

    def next_action_probabilities(self, robot_post, current) -> np.ndarray:
        """Return eq. 2.1, p(a_{t+1} | f_t, a_t): `next_action_log_probabilities` exponentiated."""
        return np.exp(self.next_action_log_probabilities(robot_post, current))

    @torch.no_grad()
    def human_next_action_probabilities(self, human_post, current) -> np.ndarray:
        """Return the predictor's law on human embeddings, p(a_{t+1} | z_h(s_h), a_t).

        Parameters
        ----------
        human_post : array_like
            Human post-conditions, shape (n, input_size) or one.
        current : array_like of int
            The action just executed (-1: none).

        Returns
        -------
        numpy.ndarray
            Shape (n, actions).
        """
        post = torch.as_tensor(np.atleast_2d(human_post), dtype=torch.float32)
        current = torch.as_tensor(np.atleast_1d(current), dtype=torch.long)
        return torch.softmax(self.predictor(self.autoencoder.encode(post), current), 1).numpy()

    @torch.no_grad()
    def reconstruction_error(self, human_post) -> float:
        """Return the mean eq. 2.2 loss per sample (standardised units)."""
        post = torch.as_tensor(np.atleast_2d(human_post), dtype=torch.float32)
        return float(self.autoencoder.reconstruction_loss(post))

    def to_bytes(self) -> bytes:
        """Return config and weights as bytes (what `save` writes).

        A model passed by value, for example to executor units on machines without a shared
        disk.
        """
        buffer = io.BytesIO()
        torch.save({"config": asdict(self.config), "state": self.state_dict()}, buffer)
        return buffer.getvalue()

    @classmethod
    def from_bytes(cls, data: bytes, source: str = "haptic model bytes") -> HapticModel:
        """Rebuild the model of `to_bytes` (``weights_only=True``: no pickled code runs).

        Parameters
        ----------
        data : bytes
            What `to_bytes` returned.
        source : str
            Where the bytes came from, for the error message.

        Returns
        -------
        HapticModel
            The model, in eval mode.

        Raises
        ------
        ValueError
            Naming ``source`` when the bytes are not such a model.
        """
        try:
            saved = torch.load(io.BytesIO(data), weights_only=True)
            model = cls(HapticConfig(**saved["config"]))
            model.load_state_dict(saved["state"])
        except Exception as error:  # torch raises many types for corrupt or foreign files
            raise ValueError(f"{source}: not a haptic model weights file ({error})") from None
        model.eval()
        return model

    def save(self, path: str | Path) -> None:
        """Write config and weights to ``path``.

        Studies write through ``atomic.write_atomically(path, model.save)``, so that a reader
        never sees half a file.
        """
        Path(path).write_bytes(self.to_bytes())

    @classmethod
    def load(cls, path: str | Path) -> HapticModel:
        """Load weights saved by `save` (``weights_only=True``: no pickled code runs).

        Parameters
        ----------
        path : str or Path
            The weights file.

        Returns
        -------
        HapticModel
            The model, in eval mode.

        Raises
        ------
        FileNotFoundError
            When ``path`` does not exist.
        ValueError
            When it is not such a file.
        """
        if not Path(path).is_file():
            raise FileNotFoundError(f"{path}: no such haptic model weights file")
        return cls.from_bytes(Path(path).read_bytes(), str(path))


def _pairing_pools(data: HapticData) -> tuple[np.ndarray, list[np.ndarray]]:
    """Per robot sample, the group of human samples it may be paired with (same action, key)."""
    use_keys = data.human_key is not None and data.robot_key is not None
    human_key = data.human_key if use_keys else np.zeros(len(data.human_action), dtype=int)
    robot_key = data.robot_key if use_keys else np.zeros(len(data.robot_action), dtype=int)
    groups: dict[tuple[int, int], int] = {}
    pools: list[np.ndarray] = []
    robot_group = np.empty(len(data.robot_action), dtype=int)
    for i, (action, key) in enumerate(zip(data.robot_action, robot_key, strict=True)):
        pair = (int(action), int(key))
        if pair not in groups:
            pool = np.flatnonzero((data.human_action == action) & (human_key == key))
            if not len(pool):
                raise ValueError(
                    f"robot sample {i} (action {action}, key {key}) has no human "
                    "post-condition of the same action to pair with"
                )
            groups[pair] = len(pools)
            pools.append(pool)
        robot_group[i] = groups[pair]
    return robot_group, pools


def _cross_entropy(loss, logits: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    """Mean cross-entropy over labelled rows (label -1 = none); 0 when no row is labelled."""
    return loss(logits, labels) if bool((labels >= 0).any()) else torch.zeros(())


def held_out_losses(
    model: HapticModel, data: HapticData, config: HapticConfig | None = None
) -> dict[str, float]:
    """Return each loss term of eq. 2.2-2.3 on ``data`` (for example a validation split).

    Without sampling: the mapping error of a robot sample is its mean 1/2 (z_r - z_h)^2 over
    every human sample it may be paired with.

    Parameters
    ----------
    model : HapticModel
        The trained model.
    data : HapticData
        The samples to score.
    config : HapticConfig, optional
        Its ``prediction_loss`` and ``beta`` (default: the model's).

    Returns
    -------
    dict of str to float
        ``reconstruct``, ``mapping``, ``prediction_human``, ``prediction_robot``,
        ``prediction`` (the terms ``config.prediction_loss`` trains; the early-stopping
        criterion) and ``planning`` = mapping + beta * prediction.
    """
    config = config or model.config
    data.check(config)
    human = torch.as_tensor(data.human_post, dtype=torch.float32)
    robot = torch.as_tensor(data.robot_post, dtype=torch.float32)
    cross_entropy = nn.CrossEntropyLoss(ignore_index=-1)
    robot_group, pools = _pairing_pools(data)
    with torch.no_grad():
        z_human = model.autoencoder.encode(human)
        z_robot = model.mapping(robot)
        errors = torch.stack(
            [
                0.5 * ((z_robot[i] - z_human[torch.as_tensor(pools[g])]) ** 2).sum(dim=1).mean()
                for i, g in enumerate(robot_group)
            ]
        )
        human_term = _cross_entropy(
            cross_entropy,
            model.predictor(z_human, torch.as_tensor(data.human_action, dtype=torch.long)),
            torch.as_tensor(data.human_next, dtype=torch.long),
        )
        robot_term = torch.zeros(())
        if data.robot_next is not None:
            robot_term = _cross_entropy(
                cross_entropy,
                model.predictor(z_robot, torch.as_tensor(data.robot_action, dtype=torch.long)),
                torch.as_tensor(data.robot_next, dtype=torch.long),
            )
        reconstruct = model.autoencoder.reconstruction_loss(human)
    prediction = human_term + (robot_term if config.prediction_loss == "both" else 0.0)
    mapping = errors.mean()
    return {
        "reconstruct": float(reconstruct),
        "mapping": float(mapping),
        "prediction_human": float(human_term),
        "prediction_robot": float(robot_term),
        "prediction": float(prediction),
        "planning": float(mapping + config.beta * prediction),
    }


def train_haptic_model(
    data: HapticData,
    config: HapticConfig | None = None,
    seed: int = 0,
    on_epoch: Callable[[int, dict[str, float]], None] | None = None,
    validation: HapticData | None = None,
) -> tuple[HapticModel, list[dict[str, float]]]:
    """Train with the two-step scheme of eq. 2.2-2.3.

    Each epoch's row holds the training losses per term (``reconstruct``, ``mapping``,
    ``prediction``, with ``prediction_human`` and ``prediction_robot``) and, given
    ``validation``, the same terms on it as ``validation_*`` (`held_out_losses`). With
    ``config.patience`` > 0 (and a validation set) training stops after ``patience`` epochs
    without a better validation L_prediction, and the weights of the best epoch are returned
    (its row has ``"kept": True``; without early stopping the last row has it).
    ``config.epochs`` must be at least 1: zero epochs would return an untrained model.
    ``on_epoch(epoch, losses)``, if given, is called after each epoch (epoch counts from 1),
    e.g. to draw a progress bar; it does not change the training.

    Parameters
    ----------
    data : HapticData
        The training arrays.
    config : HapticConfig, optional
        Sizes and settings (default: tables 2.1-2.4).
    seed : int
        Seeds torch and the batch order.
    on_epoch : callable, optional
        ``on_epoch(epoch, losses)`` after each epoch.
    validation : HapticData, optional
        A held-out split, scored after each epoch; needed for early stopping.

    Returns
    -------
    model : HapticModel
        The trained model (the best epoch's weights with early stopping).
    history : list of dict
        One row of losses per epoch.

    Raises
    ------
    ValueError
        For zero epochs, early stopping without a validation set, or bad arrays.
    """
    config = config or HapticConfig()
    if config.epochs < 1:
        raise ValueError(f"epochs must be at least 1 to train, got {config.epochs}")
    if config.patience and validation is None:
        raise ValueError("early stopping (patience > 0) needs a validation set")
    data.check(config)
    if validation is not None:
        validation.check(config)
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    model = HapticModel(config)
    human = torch.as_tensor(data.human_post, dtype=torch.float32)
    robot = torch.as_tensor(data.robot_post, dtype=torch.float32)
    human_action = torch.as_tensor(data.human_action, dtype=torch.long)
    human_next = torch.as_tensor(data.human_next, dtype=torch.long)
    robot_action = torch.as_tensor(data.robot_action, dtype=torch.long)
    robot_next = None if data.robot_next is None else torch.as_tensor(data.robot_next)
    robot_group, pools = _pairing_pools(data)
    model.autoencoder.standardise.fit(human)
    model.mapping.standardise.fit(robot)
    reconstruct_opt = torch.optim.Adam(model.autoencoder.parameters(), lr=config.learning_rate)
    planning_opt = torch.optim.Adam(
        [*model.mapping.parameters(), *model.predictor.parameters()], lr=config.learning_rate
    )
    cross_entropy = nn.CrossEntropyLoss(ignore_index=-1)
    n, m = len(human), len(robot)
    batches = max(1, -(-n // config.batch_size))
    history: list[dict[str, float]] = []
    best, best_state, waited = np.inf, None, 0
    for _ in range(config.epochs):
        model.train()
        order = rng.permutation(n)
        robot_order = rng.integers(0, m, size=batches * config.batch_size)
        totals = np.zeros(4)
        for b in range(batches):
            rows = torch.as_tensor(order[b * config.batch_size : (b + 1) * config.batch_size])
            # (i) eq. 2.2 on the autoencoder alone.
            loss = model.autoencoder.reconstruction_loss(human[rows])
            reconstruct_opt.zero_grad()
            loss.backward()
            reconstruct_opt.step()
            # (ii) eq. 2.3 on mapping + predictor; z_h is a fixed target here.
            robot_rows = robot_order[b * config.batch_size : (b + 1) * config.batch_size]
            partners = [rng.choice(pools[group]) for group in robot_group[robot_rows]]
            with torch.no_grad():
                z_target = model.autoencoder.encode(human[torch.as_tensor(partners)])
                z_human = model.autoencoder.encode(human[rows])
            robot_rows = torch.as_tensor(robot_rows)
            z_robot = model.mapping(robot[robot_rows])
            mapping_loss = 0.5 * ((z_robot - z_target) ** 2).sum(dim=1).mean()
            human_term = _cross_entropy(
                cross_entropy, model.predictor(z_human, human_action[rows]), human_next[rows]
            )
            robot_term = torch.zeros(())
            if robot_next is not None:
                # The same forward pass through mapping and predictor (eq. 2.3's single loss).
                robot_term = _cross_entropy(
                    cross_entropy,
                    model.predictor(z_robot, robot_action[robot_rows]),
                    robot_next[robot_rows],
                )
            prediction_loss = human_term + (robot_term if config.prediction_loss == "both" else 0.0)
            planning = mapping_loss + config.beta * prediction_loss
            planning_opt.zero_grad()
            planning.backward()
            planning_opt.step()
            totals += [loss.item(), mapping_loss.item(), human_term.item(), robot_term.item()]
        totals /= batches
        row = {
            "epoch": len(history) + 1,
            "reconstruct": totals[0],
            "mapping": totals[1],
            "prediction": totals[2] + (totals[3] if config.prediction_loss == "both" else 0.0),
            "prediction_human": totals[2],
            "prediction_robot": totals[3],
        }
        if validation is not None:
            model.eval()
            held = held_out_losses(model, validation, config)
            row.update({f"validation_{k}": v for k, v in held.items()})
            if held["prediction"] < best:
                best, waited = held["prediction"], 0
                best_state = {k: v.clone() for k, v in model.state_dict().items()}
                best_epoch = row["epoch"]
            else:
                waited += 1
        history.append(row)
        if on_epoch is not None:
            on_epoch(len(history), dict(row))
        if config.patience and waited >= config.patience:
            break
    if config.patience and best_state is not None:
        model.load_state_dict(best_state)
        history[best_epoch - 1]["kept"] = True
    else:
        history[-1]["kept"] = True
    model.eval()
    return model, history
