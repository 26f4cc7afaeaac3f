"""The parts of brax we build on (`Env`, `State`, `Wrapper`, `VmapWrapper`), imported
quietly: brax pulls in MuJoCo's MJX, whose import prints the absence of NVIDIA Warp to
stdout, which would break our commands' "first printed line" contract."""

import contextlib
import io

with contextlib.redirect_stdout(io.StringIO()):
    from brax.envs.base import Env, State, Wrapper  # noqa: F401
    from brax.envs.wrappers.training import VmapWrapper  # noqa: F401
