"""SuFIA record-and-replay platform: language-guided surgical sub-tasks on a simulated dVRK."""

import os

__version__ = "0.1.0"

# MuJoCo picks its GL backend at import time; offscreen EGL is the only one that works headless
# here, so it is the default unless the user chose another.
os.environ.setdefault("MUJOCO_GL", "egl")
