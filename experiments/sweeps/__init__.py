"""Monte-Carlo sweeps: the ``sweep`` command (:mod:`.engine`), its tasks, presets, cached logs and results store."""
