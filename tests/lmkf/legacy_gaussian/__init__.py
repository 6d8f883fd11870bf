"""Frozen copies of lmkf/gaussian_map.py, lmkf/ekf.py and lmkf/cubature.py at commit 56a4dce
(before the lazy-prediction rewrite), for the old-vs-new equality tests of
tests/lmkf/test_gaussian_slam_common.py. Not maintained: do not fix or extend."""
