"""PSE.fmu's FMU state: get, set with its rollback, serialize, deserialize.

:class:`FmuStates` is the part of :class:`slave.PSE` behind fmi2Get/Set/Serialize/
DeSerializeFMUstate: the state is the whole internal state (model state, drive schedules,
inputs as applied, parameters, output cache) as plain data, pickled; unpickling admits
plain data, NumPy and pse_taichi classes only (:class:`_StateUnpickler`).
"""
from __future__ import annotations

import copy
import io
import pickle

from pythonfmu.enums import Fmi2Status

STATE_FORMAT = "pse-fmu-state/1"
# attributes of PythonFMU's Fmi2Slave that a state neither holds nor rolls back
_SLAVE_OWN = ("vars", "log_queue")


class _StateUnpickler(pickle.Unpickler):
    """Unpickle an FMU state: plain data, NumPy arrays/scalars and pse_taichi classes only.

    Classes (not functions) of ``pse_taichi`` and ``numpy`` are allowed, as the state
    holds model objects (events, the mesh of a moving-mesh run); among other globals
    only NumPy's array/scalar reconstructors and a few builtin containers.
    """

    _FUNCTIONS = {
        ("numpy.core.multiarray", "_reconstruct"), ("numpy.core.multiarray", "scalar"),
        ("numpy._core.multiarray", "_reconstruct"), ("numpy._core.multiarray", "scalar"),
        ("numpy.core.numeric", "_frombuffer"), ("numpy._core.numeric", "_frombuffer"),
        ("copyreg", "_reconstructor"),
    }
    _BUILTINS = {("builtins", n) for n in ("set", "frozenset", "complex", "slice", "range", "object",
                                           "bytearray", "float", "int", "bool", "str", "list", "tuple",
                                           "dict")} | {("collections", "OrderedDict"), ("collections", "deque"),
                                                       ("collections", "defaultdict")}

    def find_class(self, module, name):
        if (module, name) in self._FUNCTIONS or (module, name) in self._BUILTINS:
            return super().find_class(module, name)
        top = module.split(".")[0]
        if top in ("numpy", "pse_taichi"):
            obj = super().find_class(module, name)
            if isinstance(obj, type):
                return obj
        raise pickle.UnpicklingError(f"FMU state: refusing to load {module}.{name}")


class FmuStates:
    """The FMU states of one PSE instance (a mixin of :class:`slave.PSE`: it rebuilds the
    model with ``self._build_model`` where a state has other parameters)."""

    _FMU_FIELDS = ("_speed", "_t0", "_failed", "_rejected", "_dirty", "_initialized", "_applied",
                   "_end_warned", "_contact_warned", "_out", "_params", "_user_set", "_reel_rate", "_reel_applied",
                   "_reel_end_warned")

    def _get_fmu_state(self):
        try:
            s = {"format": STATE_FORMAT, "scenario_toml": self._scenario_toml,
                 "built_params": dict(self._built_params), "sim": self.sim.get_state(),
                 "sim_dt": self.sim.dt}
            for k in self._FMU_FIELDS:
                s[k] = copy.deepcopy(getattr(self, k))
            return s
        except Exception as exc:
            self.log(f"getFMUstate failed: {type(exc).__name__}: {exc}", Fmi2Status.error)
            return {"format": "invalid", "error": str(exc)}

    @staticmethod
    def check_fmu_state(state) -> str | None:
        """Why ``state`` is not an FMU state of PSE.fmu (None if it is one)."""
        if isinstance(state, dict) and state.get("format") == STATE_FORMAT:
            missing = [k for k in ("scenario_toml", "built_params", "sim", "sim_dt", *FmuStates._FMU_FIELDS) if k not in state]
            return f"not a complete PSE FMU state (missing {', '.join(missing)})" if missing else None
        why = state.get("error", state.get("format")) if isinstance(state, dict) else type(state).__name__
        return f"not a PSE FMU state ({why})"

    def _set_fmu_state(self, state) -> bool:
        """Restore a state; False (logged, nothing changed) if it is refused.

        A state that fails half way (a model that cannot be rebuilt with its parameters, a
        truncated or edited model state) is undone: the instance's attributes, its model
        and the model's state and time step are put back as they were."""
        saved = {k: v for k, v in self.__dict__.items() if k not in _SLAVE_OWN}
        saved_sim = (self.sim.get_state(), self.sim.dt) if hasattr(self, "sim") else None
        try:
            self._restore(state)
            return True
        except Exception as exc:
            self._roll_back(saved, saved_sim)
            self.log(f"setFMUstate failed, state unchanged: {type(exc).__name__}: {exc}", Fmi2Status.error)
            return False

    def _restore(self, state) -> None:
        """Take ``state`` over (raises where it is refused or cannot be taken, half way)."""
        why = self.check_fmu_state(state)
        if why:
            raise ValueError(why)
        if state["scenario_toml"] != self._scenario_toml:
            # a state of an instance with other parameters: rebuild the model first
            # (a failed build is undone with the rest: the caller saved every attribute)
            self._params, self._user_set = dict(state["built_params"]), set(state["_user_set"])
            self._build_model()
        self.sim.set_state(state["sim"])
        self.sim.set_time_step(state["sim_dt"])
        for k in self._FMU_FIELDS:
            setattr(self, k, copy.deepcopy(state[k]))

    def _roll_back(self, saved: dict, saved_sim: tuple | None) -> None:
        """Put back the attributes ``saved`` and the model's state and time step ``saved_sim``."""
        for k in [k for k in self.__dict__ if k not in saved and k not in _SLAVE_OWN]:
            del self.__dict__[k]
        self.__dict__.update(saved)
        if saved_sim is not None:
            self.sim.set_state(saved_sim[0])
            self.sim.set_time_step(saved_sim[1])

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        try:
            return pickle.dumps(state, protocol=4)
        except Exception:   # never raise into PythonFMU; an empty state is refused when set
            return b""

    @staticmethod
    def _fmu_state_from_bytes(data: bytes):
        try:
            return _StateUnpickler(io.BytesIO(data)).load()
        except Exception as exc:
            return {"format": "invalid", "error": f"cannot deserialize: {exc}"}

