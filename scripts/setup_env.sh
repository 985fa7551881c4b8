#!/usr/bin/env bash
# Create or refresh .venv and the colcon install tree (nothing to do when both are current),
# then compile the DEM engine's numba kernels into their cache (about 1 s when it is warm).
# "Current" means: the pins file and every package's build inputs (package.xml, setup.py,
# setup.cfg, resource/, config/) hash to the stamp written by the last successful run.
set -euo pipefail
top=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$top"
venv="$top/.venv"
ws="$top/ros_ws"

pins_hash=$(sha256sum requirements.txt | cut -d' ' -f1)
# The build tree holds one symlink per module (--symlink-install), so a module added, moved
# or removed needs a rebuild too: the module list (names, not contents) is part of the hash.
build_hash=$( {
    find ros_ws/src -path '*/__pycache__' -prune -o \
        \( -name package.xml -o -name setup.py -o -name setup.cfg -o -path '*/resource/*' \
           -o -path '*/config/*' \) -type f -print | LC_ALL=C sort | xargs sha256sum
    find ros_ws/src -path '*/__pycache__' -prune -o -name '*.py' -type f -print | LC_ALL=C sort
} | sha256sum | cut -d' ' -f1)

if [ ! -x "$venv/bin/python" ] || [ "$(cat "$venv/.sgi_pins" 2>/dev/null)" != "$pins_hash" ]; then
    echo "[setup] creating $venv from requirements.txt" >&2
    rm -rf "$venv"
    python3 -m venv "$venv"
    "$venv/bin/python" -m pip install -q --disable-pip-version-check -r requirements.txt 2>&1 \
        | grep -v "^WARNING: Location '.*' is ignored" >&2 || true
    # The pipe hides pip's status: check the install by importing what it installed.
    "$venv/bin/python" -c 'import rclpy, sensor_msgs.msg, diagnostic_msgs.msg, std_srvs.srv, numba, mcap_ros2, rosbags, lammps, foxglove, websockets' >&2
    echo "$pins_hash" > "$venv/.sgi_pins"
    rm -f "$ws/.sgi_build"
fi

if [ ! -f "$ws/install/setup.bash" ] || [ "$(cat "$ws/.sgi_build" 2>/dev/null)" != "$build_hash" ]; then
    echo "[setup] colcon build of ros_ws" >&2
    (
        # Two shells building the same tree at once corrupt it: take turns.
        exec 9>"$top/.venv/.sgi_build.lock"
        flock 9
        cd "$ws"
        # colcon's console script must run with the venv's python, the shebang of every
        # installed executable; --symlink-install keeps edits to the sources live.
        mkdir -p log
        PATH="$venv/bin:$PATH" VIRTUAL_ENV="$venv" \
            "$venv/bin/colcon" --log-base log build --symlink-install \
            --base-paths src --build-base build --install-base install \
            > log/colcon_build.txt 2>&1 \
            || { tail -n 60 log/colcon_build.txt >&2; echo '[setup] colcon build failed' >&2; exit 1; }
    )
    echo "$build_hash" > "$ws/.sgi_build"
fi

# The engine's numba kernels compile on their first call (about a minute on 2 cores) into a
# cache beside their source. Compile them here so that the first trial, pour or test does not
# wait; with the cache current this takes about a second, after a kernel edit it recompiles.
(
    # shellcheck disable=SC1091
    source "$top/scripts/env.sh"
    python -m sgi_dem.cli compile_kernels
) >&2 || { echo '[setup] compiling the engine kernels failed' >&2; exit 1; }
