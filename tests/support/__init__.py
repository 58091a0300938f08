"""Code the tests (and bench/) import, not tests themselves: synthetic engine output, the one-node test Slurm.

Imported as `tests.support.<module>` (pytest's `pythonpath = ["."]`; `python -m bench.<script>` from the repository
root). Nothing of the installed demspec package imports it.
"""
