"""Benchmarks: each script prints ratios measured in one run (bench/README.md). Run from the repository root as
`python -m bench.<script>`; the long studies are in bench/studies/."""
