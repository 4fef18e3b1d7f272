"""The training settings as plain dataclasses, torch-free: ``catviz train``'s options
read their defaults from here (the CLI starts without importing torch), and the training
code (:mod:`catviz.train.loop`, :mod:`catviz.train.losses`) takes them as they are."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

# Data defaults of a training run (catviz.train.commands.RunConfig and the CLI).
DENSE_FALLBACK = "segments"  # catviz.train.dataset.DENSE_FALLBACKS
EVERY = 2  # keep every N-th frame of each recording
VAL_FRACTION = 0.3  # the first share of each recording validates

#: Where a recording's negative pixels come from: "outside" every positive (the paper),
#: or only the labeler's "sure-background" (:func:`catviz.labels.seeds.make_seeds`:
#: above the horizon, or more than 0.5 m above the path). On a real street the robot
#: left most ground undriven (pavements, verges); "outside" teaches all of it as
#: untraversable, "sure-background" leaves it unlabelled.
NEGATIVE_SOURCES = ("outside", "sure-background")

# A real run's recipe (catviz.train.commands.RealRuns): negatives from the labeler's sure
# background, and the route labelling only its own robot's profile (see docs/real-runs.md
# for what the other choices did to catworld capability).
REAL_NEGATIVES = "sure-background"
REAL_SHARED_LABELS = False
# Whether the real run's robot also learns on catworld frames, as a profile without
# recordings does (TrainConfig.catworld_labels_real_robots). On in the shipped recipe:
# without it the car has no label on any catworld frame and its catworld GT AUROC was
# 0.920 over three seeds; with it (and the car's dirt 0.3) 0.981 and 0.973 on seeds 0 and
# 1 from scratch, the street and the capability gap holding (docs/real-runs.md).
REAL_CATWORLD_LABELS = True

# Whether profiles without recordings also demote borrowed route pixels that are too steep
# or too stepped for them (TrainConfig.geometric_demotion; docs/real-runs.md).
GEOMETRIC_DEMOTION = True

TERMS = ("traj", "mask")


@dataclass
class LossConfig:
    """Table I / Sec. IV-A values. Counts are per profile per (global) batch."""

    tau: float = 0.07
    omega: float = 0.05
    traj_positives: int = 256
    traj_negatives: int = 1024
    mask_positives: int = 512
    mask_negatives: int = 1024
    demote_below: float = 0.4  # Table I "Trav. threshold", on Σ_c Ŝ_r ∈ [0, 1]
    # Share of each term's negatives drawn from that term's demoted pixels when the frame
    # has any (the rest uniformly from all negatives, demoted included). 0 is the paper's
    # uniform draw, in which the few demoted pixels (stairs on the other robot's route)
    # are a sliver of the negatives, far outnumbered by sky and walls. A departure from
    # Table I; 0.8 was chosen on the validation split (model card).
    demoted_negatives: float = 0.8

    def counts(self, term: str) -> tuple[int, int]:
        """(positives, negatives) per batch for ``term`` ("traj" or "mask")."""
        if term == "traj":
            return self.traj_positives, self.traj_negatives
        return self.mask_positives, self.mask_negatives

    def weight(self, term: str) -> float:
        """(1 - ω) for the trajectory term, ω for the mask term."""
        return 1.0 - self.omega if term == "traj" else self.omega


@dataclass
class TrainConfig:
    """Decoder training hyperparameters (Table I unless noted).

    batch_size: frames per global batch (each frame is decoded for every profile, so a
        step decodes batch_size x R maps; the paper's 128 does not fit a 2-core CPU).
    epochs: passes over the training frames.
    val_every: validate after every n-th epoch (and always after the last).
    max_steps: stop after this many steps in total (tests; None = all epochs).
    adam_eps: AdamW's epsilon (PyTorch default). Biases that feed a BatchNorm have a zero
        true gradient; Adam turns their rounding noise into steps of about ``lr``, which
        is harmless but not reproducible across different reduction orders.
    paired_labels: on catworld's paired runs, label each frame for BOTH robots (its own
        trajectory, and the other robot's route through the same scene). A departure
        from the paper, where each robot learns from its own frames only: with that, the
        per-robot prototypes absorb the difference between robots (they end up encoding
        each robot's training terrain), and the vector moves the map by ~0.002.
    perturb_vectors: per step and profile, the probability of decoding that profile with
        a random vector instead of its own (:func:`perturbed_vectors`), labelled by every
        route in the frame demoted by that vector. Also a departure: it is what asks the
        decoder to READ the vector (the same pixels, under vectors that differ only in a
        few classes, get opposite labels), and it ties no prototype to one vector. Off for
        the "uniform" ablation, whose decoder never sees a vector.
    bf16: run the decoder's forward under bfloat16 autocast (features, loss, BatchNorm
        statistics and the optimizer stay float32). About 1.9x faster on a CPU with AMX
        (and on GPUs); slower on CPUs without bf16 units. Validation is always float32.
    lr_schedule: "cosine" (decay from ``lr`` to 0 over all steps; a function of the step
        alone, so a resumed run follows it exactly) or "constant".
    catworld_labels_real_robots: on catworld frames, a profile that drove only real
        recordings (the street's car) learns as a profile without recordings does: every
        route in the frame, its vector demoting what it cannot cross. Off, such a profile has
        no label on any catworld frame (no paired run of it exists), so its catworld map
        is whatever its street frames taught.
    geometric_demotion: where a profile without recordings learns from every route in a
        catworld frame, the route pixels whose step or slope (from the frame's depth)
        exceeds its ``max_step_m`` / ``max_slope_deg`` are demoted as its vector demotes
        classes (:mod:`catviz.geometry.elevation`). A departure: the paper demotes by
        class alone, so a robot that cannot climb 3 cm learned kerbs and ramps from a
        legged robot's route as ground.
    """

    epochs: int = 6
    batch_size: int = 4
    lr: float = 3e-4
    weight_decay: float = 1e-2
    seed: int = 0
    val_every: int = 1
    max_steps: int | None = None
    adam_eps: float = 1e-8
    paired_labels: bool = True
    perturb_vectors: float = 0.2
    bf16: bool = False
    lr_schedule: str = "cosine"
    catworld_labels_real_robots: bool = REAL_CATWORLD_LABELS
    geometric_demotion: bool = GEOMETRIC_DEMOTION
    loss: LossConfig = field(default_factory=LossConfig)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)
