"""The call of a law slot from compiled code (:mod:`.law_slots`): the slot's address, an int64
read from the kernel's ``laws`` array, cast to a C function pointer of the slots' one signature
and called (an LLVM ``inttoptr`` and ``call``, numba's ``@intrinsic``).

The kernels take the addresses as an int64 array rather than the slot objects: numba types an
array argument in well under a microsecond, a C callback object in about 13 us, which would
cost the scalar envs several times their step."""

from __future__ import annotations

from typing import Any

from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from ..strategies.origin import MAX_LAW_CONSTANTS

_ARGS = [types.int64] * 3 + [types.float64] * (1 + MAX_LAW_CONSTANTS)


@intrinsic
def call_slot(typingctx: Any, address: Any, case: Any, first_sync: Any, first_lost: Any,
              E: Any, c0: Any, c1: Any, c2: Any, c3: Any, c4: Any, c5: Any, c6: Any, c7: Any,
              c8: Any, c9: Any, c10: Any, c11: Any) -> Any:
    """``slot(case, first_sync, first_lost, E, c0, ..., c11)`` for the slot at ``address``
    (the slots' signature, :mod:`.law_slots`: three int64, thirteen float64, a float64 back)."""
    sig = types.float64(types.int64, *_ARGS)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        fnty = ir.FunctionType(ir.DoubleType(), [ir.IntType(64)] * 3
                               + [ir.DoubleType()] * (1 + MAX_LAW_CONSTANTS))
        fn = builder.inttoptr(args[0], fnty.as_pointer())
        ints = [context.cast(builder, a, t, types.int64)
                for a, t in zip(args[1:4], signature.args[1:4])]
        floats = [context.cast(builder, a, t, types.float64)
                  for a, t in zip(args[4:], signature.args[4:])]
        return builder.call(fn, ints + floats)

    return sig, codegen
