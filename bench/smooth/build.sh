#!/bin/sh
# Builds the stand-alone smoothing driver from the core sources of this checkout:
#   bench/smooth/build.sh [SMOOTH_CPP] [OUT]   (defaults: the checkout's smooth.cpp, /tmp/smooth_alone)
# Run: OUT DUMP_DIR THREADS [ITERATIONS [EXPONENT]]  on a dump of dump_conformed.py.
set -e
here=$(cd "$(dirname "$0")" && pwd)
S=$here/../../mesher/src/core
src=${1:-$S/smooth.cpp}
out=${2:-/tmp/smooth_alone}
# smooth.cpp with the flags CMakeLists.txt gives it
g++ -O3 -g -std=c++17 -fno-math-errno -fno-trapping-math -I"$S" -c -o "$out.smooth.o" -x c++ "$src"
g++ -O3 -g -std=c++17 -I"$S" -o "$out" "$here/smooth_alone.cpp" "$out.smooth.o" "$S/voxel_indicator.cpp" \
  "$S/metrics.cpp" "$S/common.cpp" "$S/csg.cpp" "$S/indicator.cpp" -lpthread
