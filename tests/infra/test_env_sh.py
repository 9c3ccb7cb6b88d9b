"""env.sh, the one line that sets up a shell for the workspace: from a bare PATH it gives the
console entry points, the Python packages (rclpy, cctm_model, cctm_msgs) and discovery on
loopback."""

import os
import subprocess

from helpers import REPO


def test_env_sh_sets_up_a_shell():
    env = {
        k: v
        for k, v in os.environ.items()
        if not k.startswith(("ROS_AUTOMATIC", "VIRTUAL_ENV", "AMENT", "COLCON"))
    }
    env["PATH"] = "/usr/bin:/bin"
    out = subprocess.run(
        [
            "bash",
            "-c",
            f"set -u; source {REPO / 'env.sh'} && command -v model_node bringup cctm-bag && "
            "python -c 'import rclpy, cctm_model, cctm_msgs.msg; print(\"ok\")' && echo "
            "$ROS_AUTOMATIC_DISCOVERY_RANGE",
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    lines = out.stdout.split()
    assert lines[-1] == "LOCALHOST" and lines[-2] == "ok"
    assert sum(1 for line in lines if line.endswith(("/model_node", "/bringup", "/cctm-bag"))) == 3
