"""go2-workbench: train, evaluate and look inside a recurrent LiDAR stair-climbing policy for the Unitree Go2.

Data flow: ``terrain`` -> ``sim`` (MuJoCo batch) -> ``sensors`` (LiDAR, reference cloud) -> ``mdp``
(observations, rewards, terminations, outcomes) -> ``policy`` -> actions -> ``sim``. ``train`` and ``eval``
drive ``sim.env``; ``server`` + ``web_panels`` are the browser workbench.
"""

import os as _os

# Offscreen rendering needs no display: OSMesa unless the user chose another backend. MuJoCo reads this
# at import, so it is set before anything below imports mujoco.
_os.environ.setdefault("MUJOCO_GL", "osmesa")
_os.environ.setdefault("GIT_PYTHON_REFRESH", "quiet")  # rsl-rl imports GitPython at import time

# torch (via tensordict -> torch._dynamo) loads triton's native library, which segfaults when it is
# loaded after OSMesa's LLVM-based llvmpipe. Importing it first keeps every entry point safe.
import tensordict as _tensordict  # noqa: E402,F401

__version__ = "0.1.0"
