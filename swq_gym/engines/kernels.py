"""The compiled (numba) code of the engines, by what it holds: the rows' column layout
(:mod:`.layout`), the flows and linear algebra (:mod:`.kernel_flows`), the strategy periods and
the compiled engine's step (:mod:`.periods`) and the env steps (:mod:`.env_steps`). This module
gathers their names (``swq_gym.engines.kernels`` as before). Compiled code may live in several
files: numba's on-disk cache is stamped with a digest of every file of
:data:`swq_gym._numba_cache.KERNEL_SOURCES` (numba alone checks only the file of the function it
compiles, so a kernel calling into another file would keep a stale copy of it), and
:func:`kernel` refuses a function from a file outside that set."""

from __future__ import annotations

from .._numba_cache import kernel  # noqa: F401
from ..budget_laws import LAWS as BUDGET_LAWS  # noqa: F401
from .env_steps import *  # noqa: F403
from .env_steps import _budget_left, _opponent_wants, _step_row  # noqa: F401
from .kernel_flows import *  # noqa: F403
from .layout import *  # noqa: F403
from .periods import *  # noqa: F403
from .periods import _et_rebuild  # noqa: F401
