"""Real data: the ``victoria-park`` command (the loader is :mod:`lmkf.datasets.victoria_park`)."""
