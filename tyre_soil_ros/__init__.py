"""tyre_soil_ros: adaptive tyre inflation on deformable soil (Emam et al., 2011) for ROS 2."""

import os

# The core works on 6x6-8x8 matrices, where multi-threaded BLAS only adds overhead (measured:
# 1.5 ms instead of 0.11 ms per plant step with the default OpenBLAS threads on 2 cores). Set
# before numpy is first imported; an explicit user setting wins.
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

__version__ = '0.1.0'
