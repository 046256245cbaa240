"""Shared test setup: import the package first so MUJOCO_GL and the library load order are set."""

import workbench  # noqa: F401  (sets MUJOCO_GL=osmesa before mujoco is imported)
