"""zspuffin: simulator and control toolkit for unmanned aerial-aquatic vehicles.

Importing the package changes nothing in JAX. ``zspuffin.configure()`` turns on what the
project's figures assume (float64, JAX's persistent compilation cache in
``$ZSPUFFIN_CACHE_DIR``, zspuffin's XLA:CPU settings); call it first, before any JAX
computation (see ``zspuffin.config``). The ``zspuffin`` command line calls it for you.
"""

from .config import configure  # noqa: E402
from .control.gaits import ControllerFileError, CPGController, cpg_inputs, load_cpg_config, run_cpg  # noqa: E402
from .control.vectored import VectoredController, load_vectored_config, vectored_inputs  # noqa: E402
from .environment import jonswap_sea, make_environment, regular_wave  # noqa: E402
from .core.frames import euler_from_quat, quat_from_euler  # noqa: E402
from .vehicle.loader import VehicleFileError, load_vehicle  # noqa: E402
from .sim import Hold, Trajectory, rollout, rollout_batch  # noqa: E402
from .core.types import Controls, Environment, State, VehicleParams, make_state, zero_controls  # noqa: E402

__all__ = [
    "CPGController", "ControllerFileError", "Controls", "Environment", "Hold", "State", "Trajectory", "configure",
    "VectoredController", "load_vectored_config", "vectored_inputs",
    "VehicleFileError", "VehicleParams", "cpg_inputs", "euler_from_quat", "jonswap_sea", "load_cpg_config",
    "load_vehicle", "make_environment", "make_state", "quat_from_euler", "regular_wave", "rollout", "rollout_batch",
    "run_cpg",
    "zero_controls",
]

from .control.sensors import Sensed, SensorFileError, load_sensors, sensed_inputs  # noqa: E402

__all__ += ["Sensed", "SensorFileError", "load_sensors", "sensed_inputs"]
