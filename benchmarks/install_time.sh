#!/bin/bash
# The install step of `make` timed two ways, in fresh virtual environments, one after the other:
#   pip: the rest of the install (everything but torch) by pip, as the Makefile did before uv;
#   uv:  the rest by `uv pip install`, as the Makefile does now.
# torch comes from pip in both (a local file where the machine has one). Usage, from the repository root:
#   bash benchmarks/install_time.sh [ROUNDS]      (default 2; each round builds two venvs under /tmp)
set -u
rounds=${1:-2}
for round in $(seq "$rounds"); do
  for how in pip uv; do
    d=/tmp/swarmwall-install-$how; rm -rf "$d"
    s=$(date +%s.%N)
    python3.11 -m venv "$d"
    "$d/bin/python" -m pip install -q --upgrade pip uv -c constraints.txt
    "$d/bin/python" -m pip install -q torch==2.13.0 -c constraints.txt
    m=$(date +%s.%N)
    if [ "$how" = pip ]; then
      "$d/bin/python" -m pip install -q -e '.[all,dev]' -c constraints.txt
    else
      "$d/bin/uv" pip install -q --python "$d/bin/python" -e '.[all,dev]' -c constraints.txt
    fi
    rc=$?
    e=$(date +%s.%N)
    printf 'round %s %s: exit %s, venv+pip+torch %.0f s, the rest %.0f s, total %.0f s, load %s\n' \
      "$round" "$how" "$rc" "$(echo "$m - $s" | bc)" "$(echo "$e - $m" | bc)" "$(echo "$e - $s" | bc)" \
      "$(cut -d' ' -f1 /proc/loadavg)"
  done
done
