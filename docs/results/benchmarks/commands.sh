#!/bin/sh
# The table of docs/benchmarks.md: every benchmark with its defaults, on the machine at hand.
# The Victoria Park data set is read from $LMKF_VICTORIA_PARK (docs/victoria_park.md).
nice -n 10 lmkf-gym bench all --markdown > docs/results/benchmarks/table.md
