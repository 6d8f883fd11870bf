#!/bin/sh
# ekf_compass recorded in the old and the new feeding order (CHANGELOG.md 2026-12-25); output: compare.txt
PYTHONPATH=tests/checkout nice -n 10 python docs/results/ekf_compass_order/compare.py 10 > docs/results/ekf_compass_order/compare.txt
