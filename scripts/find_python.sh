#!/usr/bin/env bash
# Print the first CPython 3.10-3.12 interpreter on PATH (the range the ROS 2 Jazzy wheels exist for).
for candidate in python3 python3.12 python3.11 python3.10; do
  exe=$(command -v "$candidate" 2>/dev/null) || continue
  if "$exe" -c 'import sys; sys.exit(0 if (3, 10) <= sys.version_info[:2] <= (3, 12) else 1)' 2>/dev/null; then
    echo "$exe"
    exit 0
  fi
done
echo "error: halfcar_ros needs CPython 3.10, 3.11 or 3.12 (the ROS 2 Jazzy wheels on PyPI exist only for those);" \
     "install one (e.g. 'apt-get install python3.11 python3.11-venv' or pyenv) and run make again" >&2
exit 1
