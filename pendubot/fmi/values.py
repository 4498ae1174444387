"""Typed get/set of FMI 2.0 variables on an fmpy FMU2Slave, one call per base type (Real, Integer, ...).

Non-OK statuses surface as fmpy's FMICallException, as from the slave's own methods.
"""
from fmpy.fmi1 import FMICallException, fmi1Warning as fmi2Warning
from fmpy.fmi2 import fmi2Real, fmi2ValueReference

_KIND = {"Real": "Real", "Integer": "Integer", "Enumeration": "Integer", "Boolean": "Boolean", "String": "String"}
_GETTERS = {"Real": lambda s: s.getReal, "Integer": lambda s: s.getInteger, "Boolean": lambda s: s.getBoolean,
            "String": lambda s: s.getString}
_SETTERS = {"Real": lambda s: s.setReal, "Integer": lambda s: s.setInteger, "Boolean": lambda s: s.setBoolean,
            "String": lambda s: s.setString}
_CASTS = {"Real": float, "Integer": int, "Boolean": bool, "String": str}


def by_type(variables):
    """[(kind, indices)] grouping variables (fmpy ModelVariables) by FMI base type."""
    groups = {}
    for i, v in enumerate(variables):
        groups.setdefault(_KIND[v.type], []).append(i)
    return groups.items()


def get_values(slave, variables):
    transfer = _transfer(slave, variables)
    if transfer is not None:
        return transfer.get()
    out = [None] * len(variables)
    for kind, idx in by_type(variables):
        for i, value in zip(idx, _GETTERS[kind](slave)([variables[i].valueReference for i in idx])):
            out[i] = value
    return out


def set_values(slave, variables, values):
    transfer = _transfer(slave, variables)
    if transfer is not None:
        return transfer.set(values)
    for kind, idx in by_type(variables):
        cast = _CASTS[kind]
        _SETTERS[kind](slave)([variables[i].valueReference for i in idx], [cast(values[i]) for i in idx])


class _Transfer:
    """fmi2Get/SetReal of one list of Real variables on one instance, with its ctypes arrays made once: what fmpy's
    getReal/setReal do (same C call, same conversions, FMICallException above fmi2Warning), without rebuilding the
    arrays on every call (a master moves the same lists at every communication point)."""

    def __init__(self, slave, variables):
        n = len(variables)
        self.n, self.component = n, slave.component
        self.vrs = (fmi2ValueReference * n)(*[v.valueReference for v in variables])
        self.buffer = (fmi2Real * n)()
        self.get_real, self.set_real = slave._functions["fmi2GetReal"], slave._functions["fmi2SetReal"]

    def get(self):
        status = self.get_real(self.component, self.vrs, self.n, self.buffer)
        if status > fmi2Warning:
            raise FMICallException(function="fmi2GetReal", status=status)
        return list(self.buffer)

    def set(self, values):
        buffer = self.buffer
        for i, value in enumerate(values):
            buffer[i] = value
        status = self.set_real(self.component, self.vrs, self.n, buffer)
        if status > fmi2Warning:
            raise FMICallException(function="fmi2SetReal", status=status)


def _transfer(slave, variables):
    """The slave's _Transfer for these variables (all Real), made on first use; None for other types, or when fmpy
    logs the calls (fmiCallLogger) or is not the fmpy this was written against (then fmpy's own methods run)."""
    transfers = getattr(slave, "_pendubot_transfers", None)
    if transfers is None:
        usable = getattr(slave, "fmiCallLogger", None) is None and isinstance(getattr(slave, "_functions", None), dict)
        transfers = slave._pendubot_transfers = {} if usable else False
    if transfers is False:
        return None
    key = tuple([(v.valueReference, v.type) for v in variables])
    transfer = transfers.get(key)
    if transfer is None:
        if not all(v.type == "Real" for v in variables) or slave.component is None:
            return None
        transfer = transfers[key] = _Transfer(slave, variables)
    return transfer


def cast(variable):
    """The Python type a value of this variable is set as: float for a Real, int for an Integer, ..."""
    return _CASTS[_KIND[variable.type]]
