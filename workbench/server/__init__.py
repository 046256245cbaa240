"""The browser workbench (``go2-workbench serve``): viser server, simulation thread, and the bridge between them.

``sim_loop`` owns the env and the policy; ``bridge`` carries commands in and snapshots
out; ``scene_convert`` turns the MuJoCo model, stairs and LiDAR field of view into meshes; ``analysis`` reads the
hidden-state PCA / probes; ``jobs`` runs training and evaluation in the background; ``catalog`` finds checkpoints.
The GUI lives in the top-level ``web_panels`` package, which imports only ``bridge``; ``workbench.app``
assembles the two (nothing here imports ``web_panels``).
"""
