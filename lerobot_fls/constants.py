"""The task's layout in one place: the command u, the endoscope image, the control rate, episode lengths;
and the environment ``lerobot-train`` runs in.

u (8,) in the board frame (``lerobot_fls.layout``): the left then the right forceps-tip target xyz (m),
then the left and right jaw commands (a jaw closes, h = 1, at ``JAW_CLOSED_THRESHOLD`` and above). The
env's action, its ``agent_pos`` (the command in force) and the datasets' ``action`` / ``observation.state``
all have this layout.
"""

U_NAMES = (
    "left_tip_x_m",
    "left_tip_y_m",
    "left_tip_z_m",
    "right_tip_x_m",
    "right_tip_y_m",
    "right_tip_z_m",
    "left_jaw_closed",
    "right_jaw_closed",
)
U_DIM = len(U_NAMES)
Z_INDICES = (2, 5)
"""Columns of u holding z_ref of the left and the right tip."""
JAW_INDICES = (6, 7)
JAW_CLOSED_THRESHOLD = 0.5
FEEDBACK_NAMES = ("left_force_z_n", "right_force_z_n")
"""The feedback an operator receives: the force along z on the left, right device (N)."""

CAMERA = "endoscope"
IMAGE_KEY = f"observation.images.{CAMERA}"
IMAGE_SIZE = (128, 96)
"""(width, height) of the endoscope image (pixels)."""

CONTROL_PERIOD_S = 0.1
CONTROL_RATE_HZ = round(1.0 / CONTROL_PERIOD_S)
EPISODE_STEPS = 400
"""Evaluation episodes: 40 s at 10 Hz (the simulated surgeon takes 24-35 s, the oracle 13 s)."""
COLLECTION_EPISODE_STEPS = 900
"""A demonstration that takes longer (90 s) counts as failed."""

TRAINING_ENV = {
    "OMP_NUM_THREADS": "1",
    "THP_MEM_ALLOC_ENABLE": "1",
    "MALLOC_MMAP_MAX_": "0",
    "MALLOC_TRIM_THRESHOLD_": str(2**40),
}
"""Environment variables of every ``lerobot-train`` run (``make rnnpb``, the experiment's cells). One torch
thread: on 2 cores the main process and the data workers otherwise oversubscribe the CPU. The others
change no number, only where memory comes from: each update allocates tensors of hundreds of MB (a
batch's 8 x 331 frames as float, 390 MB; the autoencoder's activations), which glibc would map fresh
from the kernel and hand back on free, every page faulted in and zeroed again at the next update.
PyTorch backs them with transparent huge pages, and glibc serves them from its heap and keeps the
freed memory there for the next update (no mmap, no trimming); other C libraries ignore the two."""
