"""The engine tier: tests that run LIGGGHTS or LAMMPS (marked `engine` by this folder's conftest.py)."""
