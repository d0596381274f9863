#!/bin/sh
# Produce tests/fixtures/pcl_grouping/*_pcl.txt once. Needs: apt-get install -y libpcl-dev
set -e
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
out="$root/tests/fixtures/pcl_grouping"
build=$(mktemp -d)
g++ -O2 -std=c++17 "$here/pcl_grouping.cpp" -o "$build/pcl_grouping" \
  -I/usr/include/pcl-1.13 -I/usr/include/eigen3 \
  -lpcl_recognition -lpcl_registration -lpcl_features -lpcl_search -lpcl_kdtree -lpcl_common
"$root/.venv/bin/python" "$here/make_inputs.py" "$out"
for f in "$out"/case*_input.txt; do
  "$build/pcl_grouping" "$f" "${f%_input.txt}_pcl.txt"
done
rm -rf "$build"
