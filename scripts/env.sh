# Source this (bash) after scripts/setup_env.sh: the venv, the colcon install tree, and DDS
# kept on this machine. The ROS domain is the same in every shell, so nodes started in
# different terminals see each other: a ROS_DOMAIN_ID already set is kept; otherwise the
# number in the file .ros_domain_id at the top of the checkout (set it once:
# echo 57 > .ros_domain_id; not versioned); otherwise the project's default, 42.
# (Tests and simulated campaigns choose their own domains: tests/conftest.py.)
_sgi_top=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
# shellcheck disable=SC1091
source "$_sgi_top/.venv/bin/activate"
# colcon's setup.bash reads unset variables; relax nounset while it runs.
_sgi_nounset=$(set +o | grep nounset)
set +u
# shellcheck disable=SC1091
source "$_sgi_top/ros_ws/install/setup.bash"
eval "$_sgi_nounset"
export AMENT_PREFIX_PATH="${AMENT_PREFIX_PATH:+$AMENT_PREFIX_PATH:}$VIRTUAL_ENV"
_sgi_pylib=$("$VIRTUAL_ENV/bin/python" -c 'import sys; print(f"python{sys.version_info[0]}.{sys.version_info[1]}")')
export LD_LIBRARY_PATH="$VIRTUAL_ENV/lib:$VIRTUAL_ENV/lib/$_sgi_pylib/site-packages/lammps${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
if [ -z "${ROS_DOMAIN_ID:-}" ] && [ -f "$_sgi_top/.ros_domain_id" ]; then
    ROS_DOMAIN_ID=$(tr -d '[:space:]' < "$_sgi_top/.ros_domain_id")
fi
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-42}"
case "$ROS_DOMAIN_ID" in
    ''|*[!0-9]*) echo "env.sh: ROS_DOMAIN_ID '$ROS_DOMAIN_ID' is not a number 0-232" >&2 ;;
    *) [ "$ROS_DOMAIN_ID" -le 232 ] \
           || echo "env.sh: ROS_DOMAIN_ID $ROS_DOMAIN_ID is above 232 (Fast DDS ports)" >&2 ;;
esac
export SGI_TOP="$_sgi_top"
export PYTHONPATH="$_sgi_top${PYTHONPATH:+:$PYTHONPATH}"
export MPLBACKEND=Agg
unset _sgi_top _sgi_pylib _sgi_nounset
