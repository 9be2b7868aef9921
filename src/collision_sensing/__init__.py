"""collision-sensing: find, isolate and localise collisions on robot arms from a base F/T sensor."""

import os as _os

__version__ = "0.1.0"

# The work is many small linear-algebra calls (6x6 systems, 3-vectors): a threaded BLAS only adds
# contention there (3x slower end to end on 2 cores). Set before numpy loads; a user's choice wins.
for _var in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")
