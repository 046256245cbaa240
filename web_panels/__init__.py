"""One small module per workbench panel: scene, stairs, lidar, hidden_state, episode, checkpoints, evaluation,
training.

Contract: ``build(server, bridge)`` creates the panel's GUI (inside whatever folder or tab the caller opened) and
registers its periodic ``update(snapshot)`` views with ``bridge.add_view``. GUI callbacks only submit commands
(``workbench.server.bridge``); views only read the snapshot. No panel touches MuJoCo data.

Imports go one way: a panel imports nothing of ``workbench`` but ``workbench.server.bridge`` (its commands, the
``Snapshot`` and its methods, the static info); what a panel draws or offers is computed in ``workbench/server``.
``workbench.app`` assembles the panels; nothing in ``workbench/server`` imports this package
(``tests/test_imports.py``).
"""
