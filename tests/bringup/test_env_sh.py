"""scripts/env.sh gives every shell the same ROS domain (the README starts nodes in separate
terminals); it used to derive one from each shell's pid."""

import os
from pathlib import Path
import subprocess

TOP = Path(__file__).resolve().parents[2]


def domain_of_new_shell(env: dict[str, str]) -> str:
    result = subprocess.run(['bash', '-c', f'source {TOP}/scripts/env.sh && echo $ROS_DOMAIN_ID'],
                            env=env, capture_output=True, text=True, timeout=60, check=True)
    return result.stdout.split()[-1]


def test_every_shell_gets_the_same_domain(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != 'ROS_DOMAIN_ID'}
    shells = {domain_of_new_shell(env) for _ in range(3)}
    assert len(shells) == 1, shells
    assert domain_of_new_shell({**env, 'ROS_DOMAIN_ID': '17'}) == '17'
