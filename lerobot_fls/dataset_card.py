"""The dataset card of a collected dataset, made by LeRobot's own card builder with the project's sections.

``card_kwargs`` fills LeRobot's card template (``create_lerobot_dataset_card``: front matter with
``task_categories: robotics``, ``configs`` and tags, the ``meta/info.json`` structure, the citation)
with what this project knows about the data: the task, the collection protocol, the constraint set,
what simulation means here and the limitations. The local ``README.md``, ``fls push --dry-run`` and
the card ``fls push`` sends after uploading the folder all come from ``build_card``.
"""

from __future__ import annotations

from huggingface_hub import DatasetCard
from lerobot.datasets import LeRobotDatasetMetadata
from lerobot.datasets.utils import create_lerobot_dataset_card

from lerobot_fls.haptics import DEVICE_MAX_FORCE_N
from lerobot_fls.layout import ARMS
from lerobot_fls.validation import read_validation

LICENSE = "apache-2.0"
TAGS = ["lerobot-fls", "surgical-robotics", "laparoscopy", "peg-transfer", "simulation"]
PAPER_URL = "https://arxiv.org/abs/2405.03440"
HOMEPAGE = "https://haraduka.github.io/fls-imitation"
PAPER_BIBTEX = """@inproceedings{kawaharazuka2024fls,
  title         = {Robotic Constrained Imitation Learning for the Peg Transfer Task in Fundamentals of Laparoscopic Surgery},
  author        = {Kawaharazuka, Kento and Okada, Kei and Inaba, Masayuki},
  booktitle     = {IEEE International Conference on Robotics and Automation (ICRA)},
  year          = {2024},
  eprint        = {2405.03440},
  archivePrefix = {arXiv}
}"""


def _validation_section(validation: dict | None) -> str:
    """The card's account of third-party validation (``lerobot_fls.validation``), and what to expect of it."""
    expected = (
        "Findings to expect: the jaw dimensions (6, 7) are binary, so validators report values at their "
        "minimum, discontinuities and unchanging dimensions; in Normal data `feedback_force_z` is zero by "
        "design (no feedback), which a validator may flag as a possible broken sensor; in Constrained data it "
        "is zero except while a tip is outside its band, so its non-zero values count as outliers."
    )
    if validation is None:
        return f"### Validation\n\nNot validated here (`datasets_scripts/validate.py` runs lerobot-doctor). {expected}\n"
    rows = "\n".join(
        f"| {c['name']} | {c['severity']} | {'; '.join(c['messages']) or '-'} |" for c in validation["checks"]
    )
    return (
        f"### Validation\n\n{validation['tool']} {validation['version']} (`check`), overall "
        f"**{validation['overall']}**:\n\n| check | result | findings |\n|---|---|---|\n{rows}\n\n{expected}\n"
    )


def _description(
    repo_id: str, sidecar: dict, image_shape: tuple[int, ...], validation: dict | None = None
) -> str:
    mode = sidecar["mode"]
    protocol = sidecar["protocol"]
    episodes = sidecar["episodes"]
    failed = sum(1 for e in episodes if not e["success"])
    operator = protocol["operator"]
    constraints = sidecar["constraints"]
    height, width = image_shape[:2]
    how = (
        "with force feedback: per phase, z bounds from one exemplary demonstration; a tracker follows the "
        "phase online and a spring force (k_p = {k_p:g} N/m, at most {f_max:g} N) pushes the operator's "
        "devices back inside the band".format(k_p=constraints["k_p_n_per_m"], f_max=DEVICE_MAX_FORCE_N)
        if mode == "constrained"
        else "without force feedback (the paper's Normal baseline); phases and bounds are still tracked and "
        "recorded, and `feedback_force_z` is zero by design"
    )
    phases = "\n".join(
        f"| {p['index']} | {p['name']} | "
        + " | ".join(
            f"{1e3 * p['z_bounds_m'][arm][0]:.1f} to {1e3 * p['z_bounds_m'][arm][1]:.1f}" for arm in ARMS
        )
        + " |"
        for p in constraints["phases"]
    )
    kept = f"{len(episodes) - failed} successful demonstrations" + (
        f" and {failed} failed ones (marked `success: false` in `meta/fls_collection.json`)" if failed else ""
    )
    kept_rule = (
        "failed attempts are kept" if protocol["keep_failures"] else "only successful demonstrations are kept"
    )
    if "type" in operator:  # another operator than the default simulated surgeon
        who = (
            f"the LeRobot teleoperator `{operator['type']}` (its parameters are in "
            "`meta/fls_collection.json`)."
        )
    else:
        who = f"""a simulated surgeon at two haptic devices (lerobot-fls `SimulatedSurgeon`). It reads the ring \
pose and the jaw contacts from the simulator and adds the errors of a person judging them from a \
monocular image: a depth (z) misjudgement drawn per approach (std {1e3 * operator["depth_bias_std_m"]:g} mm), \
a lateral error (std {1e3 * operator["lateral_noise_std_m"]:g} mm), a low-pass tremor, pauses at aim points, \
per-episode speed and carry height, and re-grasps after a failed grasp."""
    return f"""**{repo_id}**

FLS peg transfer in simulation (the lerobot-fls MuJoCo scene): {kept}, collected {how}.
Mode: **{mode}**. Each demonstration moves a rubber ring from one of three source pegs to the target peg:
the right Maryland dissector grasps and lifts it, hands it over mid-air to the left one, which threads it
on the target peg. Two Franka Panda arms hold the forceps through fixed ports (port-constrained inverse
kinematics); a monocular endoscope watches. 10 fps; the task string names the source peg.

### Features

| feature | shape | meaning |
|---|---|---|
| `observation.images.endoscope` | {height}x{width}x3 video (H.264) | endoscope image at frame t |
| `observation.state` | 8 | u_t: tip targets xyz left, right (m, board frame: origin at the board's centre, x to the robots' right, y into the box, z up), jaw states left, right (1 closed) |
| `action` | 8 | u_(t+1), the next command, same layout |
| `phase` | 1 | phase index from the online transition condition S |
| `z_bounds` | 4 | z bounds of that phase (m): left min, left max, right min, right max |
| `feedback_force_z` | 2 | force on the left, right device along z (N) while u_(t+1) was produced |

The jaw dimensions of `observation.state` and `action` are binary (open 0, closed 1), as the paper's
forceps command is.

{_validation_section(validation)}
### How it was made

- Operator: {who}
- Protocol: {protocol["episodes_per_peg"]} demonstrations per source peg, seed {protocol["seed"]}; each slot is \
tried up to {protocol["max_attempts"]} times; {kept_rule} ({sidecar["attempts"]} attempts in all).
- Constraints, from the exemplary demonstration (S with n_stop = \
{constraints["transition_condition"]["n_stop"]}; {constraints["collection_n_stop"]} during collection), z bounds per phase in mm:

| phase | name | left z | right z |
|---|---|---|---|
{phases}

`meta/fls_collection.json` holds the constraint set, the protocol, the operator's parameters and one record
per episode (source peg, seed, success, frames, grasp attempts); LeRobot's dataset tools
(`lerobot-edit-dataset`) do not copy it.

### Simulation, and its limits

Everything here is simulated: MuJoCo contact physics (rigid ring, capsule pegs, force-limited jaws), a
rendered endoscope without smoke, glare or tissue, and a scripted operator rather than a person. The
operator's depth errors are a model of monocular depth misjudgement, not a measurement of surgeons. Use
the data to study learning methods and the effect of the constraints; results do not transfer to a
clinical or physical setup without validation there.
"""


def card_kwargs(meta: LeRobotDatasetMetadata, repo_id: str, sidecar: dict) -> dict:
    """The template fields of LeRobot's card for the dataset of ``meta`` published as ``repo_id``: what
    ``LeRobotDataset.push_to_hub(tags=TAGS, license=LICENSE, **card_kwargs(...))`` forwards to
    ``create_lerobot_dataset_card``. Validation findings at the dataset's root are included."""
    shape = tuple(meta.features["observation.images.endoscope"]["shape"])
    return {
        "url": HOMEPAGE,
        "paper": PAPER_URL,
        "citation_bibtex": PAPER_BIBTEX,
        "dataset_description": _description(repo_id, sidecar, shape, read_validation(meta.root)),
    }


def build_card(meta: LeRobotDatasetMetadata, repo_id: str, sidecar: dict) -> DatasetCard:
    """The card of the dataset of ``meta`` published as ``repo_id``, built exactly as ``push_to_hub`` does."""
    return create_lerobot_dataset_card(
        tags=TAGS,
        dataset_info=meta.info,
        license=LICENSE,
        repo_id=repo_id,
        **card_kwargs(meta, repo_id, sidecar),
    )
