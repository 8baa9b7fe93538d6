#!/bin/sh
# Builds the stand-alone smoothing driver from the core sources of this checkout:
#   bench/smooth/build.sh [SMOOTH_DIR] [OUT]   (defaults: the checkout's smooth/ folder, /tmp/smooth_alone)
# Run: OUT DUMP_DIR THREADS [ITERATIONS [EXPONENT]]  on a dump of dump_conformed.py.
set -e
here=$(cd "$(dirname "$0")" && pwd)
S=$here/../../mesher/src/core
src=${1:-$S/smooth}
out=${2:-/tmp/smooth_alone}
# the smoothing, the statistics and q with the flags CMakeLists.txt gives them
for f in "$src"/*.cpp "$S"/metrics/*.cpp "$S/base/quality.cpp"; do
  g++ -O3 -g -std=c++17 -fno-math-errno -fno-trapping-math -I"$S" -c -o "$out.$(basename "$f" .cpp).o" "$f"
done
g++ -O3 -g -std=c++17 -I"$S" -o "$out" "$here/smooth_alone.cpp" "$out".*.o "$S"/indicator/*.cpp \
  "$S/parallel/pool.cpp" -lpthread
