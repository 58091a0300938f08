"""The fast tier: no engine, no Slurm (`make test-fast`). A test here that runs an engine carries @pytest.mark.engine."""
