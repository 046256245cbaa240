"""One small module per workbench panel: scene, stairs, lidar, hidden_state, episode, checkpoints, evaluation,
training.

Contract: ``build(server, bridge)`` creates the panel's GUI (inside whatever folder or tab the caller opened) and
registers its periodic ``update(snapshot)`` views with ``bridge.add_view``. GUI callbacks only submit commands
(``workbench.server.bridge``); views only read the snapshot. No panel touches MuJoCo data.
"""
