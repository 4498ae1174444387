"""Typed get/set of FMI 2.0 variables on an fmpy FMU2Slave, one call per base type (Real, Integer, ...).

Non-OK statuses surface as fmpy's FMICallException, as from the slave's own methods.
"""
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
    out = [None] * len(variables)
    for kind, idx in by_type(variables):
        for i, value in zip(idx, _GETTERS[kind](slave)([variables[i].valueReference for i in idx])):
            out[i] = value
    return out


def set_values(slave, variables, values):
    for kind, idx in by_type(variables):
        cast = _CASTS[kind]
        _SETTERS[kind](slave)([variables[i].valueReference for i in idx], [cast(values[i]) for i in idx])


def cast(variable):
    """The Python type a value of this variable is set as: float for a Real, int for an Integer, ..."""
    return _CASTS[_KIND[variable.type]]
