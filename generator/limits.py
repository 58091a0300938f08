"""Resource limits: every scenario key that scales memory, disk or time is bounded before anything is allocated or run.

The scenario check (generator/scenario.py) and the packing CSV reader (generator/packing_csv.py) refuse a value past
one of these with one line naming the key and the limit. Imports nothing.

The workstation this toolkit targets has 24 GB of RAM (2 cores); the limits keep one run inside ~16 GiB and inside
what the engines accept. Memory per particle (bench/memory_per_particle.py, 20 000 spheres): the generator needs
~0.4 kB per lattice particle and ~1.1 kB per jiang particle; LIGGGHTS 3.8 ~0.9 kB per particle in the gas phase
("Memory usage per processor" of log.liggghts: 79 MB for a 40^3-cell tiny lattice of 64 000 spheres, 25 MB for
tiny's 200), more in a dense packing (neighbour lists, contact history). At 4 kB per particle, generator or engine,
16 GiB hold 4e6 particles.
"""
from __future__ import annotations

MAX_PARTICLES = 4_000_000
# A lattice with fill_order = "centred" sorts all its cells (~12 eight-byte arrays per cell): 1e8 cells ~ 10 GB.
MAX_LATTICE_CELLS = 100_000_000
# Every atom-type pair is a deck entry ((n + 1)^2 per table; LAMMPS adds one wall fix per class and wall): 366
# classes (poly, tolerance 0.002) gave a 4.7 MB compaction deck that LIGGGHTS read and ran in 5.6 s; 500 ~ 9 MB.
MAX_SIZE_CLASSES = 500
# LAMMPS and LIGGGHTS read `run N` as a 32-bit int (N > 2^31 - 1: "Invalid run command N value").
MAX_STAGE_STEPS = 2**31 - 1
# thermo.csv is read whole by pandas (~20 columns of 8 bytes): 1e7 rows ~ 1.6 GB.
MAX_THERMO_ROWS = 10_000_000
# particles.dump: frames x particles x ~250 bytes (13 columns at full precision); 50 GiB per stage on disk.
MAX_DUMP_BYTES = 50 * 2**30
DUMP_BYTES_PER_PARTICLE = 250
# a packing CSV row is five numbers of at most ~25 characters: 128 bytes per line bounds a file of MAX_PARTICLES rows
MAX_CSV_LINE_BYTES = 128
