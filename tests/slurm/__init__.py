"""The Slurm tier: tests against the one-node test Slurm of tests/support/slurm_cluster.py (marked `slurm`)."""
