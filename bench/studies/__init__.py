"""The long studies (hours on 2 cores, resumable sweeps): the paper reproduction, the speed convergence, the engine
split, the model options, the readings of Eq. (14) and the insert/pack density. Run from the repository root as
`python -m bench.studies.<script>` (bench/README.md); results: docs/."""
