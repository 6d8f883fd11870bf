"""The ``lmkf-gym`` commands, one sub-package per job: navigation, sweeps, analysis, bench, realdata; ``cli`` dispatches."""
