"""The benchmarks: figures of this machine, printed, never asserted.

Each module is one benchmark, run from the repository root after `make setup`
and `. scripts/env.sh` as `python -m benchmarks.<name> [--help]`;
`python -m benchmarks` (`make bench`) runs them all with their defaults. What
they share (the install's environment, helper processes, /proc, the load and
the report) is written once, in common.py and procfs.py; docs/BENCHMARKS.md
holds their figures with the machine and the date they were taken on.
Not part of the installed package: they start the colcon install's nodes.
"""
