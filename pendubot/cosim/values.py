"""Values for FMU variables as a scenario gives them: the right type (integers stay integers), inside the FMU's
declared min/max, and a warning for values that are possible but probably a mistake (an angle beyond one turn)."""
import math


VALUE_TYPES = {"Real": "a number", "Integer": "an integer", "Enumeration": "an integer", "Boolean": "true or false",
               "String": "a string"}


def value_problem(variable, value):
    """Why `value` cannot be given to `variable` (an fmpy ModelVariable), or None. Integers stay integers: 7.5 for an
    Integer is refused, not truncated."""
    kind = variable.type
    if kind == "Boolean":
        ok = isinstance(value, bool)
    elif kind == "String":
        ok = isinstance(value, str)
    elif isinstance(value, bool) or not isinstance(value, (int, float)):
        ok = False
    else:
        ok = kind == "Real" or float(value).is_integer()
    if not ok:
        return f"{variable.name} is {kind}: give {VALUE_TYPES.get(kind, kind)}, not {value!r}"
    return bound_problem(variable, value)


def bound_problem(variable, value):
    """Why a number is outside the variable's declared min/max (modelDescription.xml), or None."""
    low, high = (None if b is None else float(b) for b in (variable.min, variable.max))
    if variable.type in ("Real", "Integer") and not ((low is None or value >= low) and (high is None or value <= high)):
        span = f"in [{low:g}, {high:g}]" if low is not None and high is not None else (
            f">= {low:g}" if low is not None else f"<= {high:g}")
        return f"{variable.name} = {value!r} must be {span} (the FMU's declared min/max)"
    return None


def implausible(variable, value):
    """A warning for a value that is possible but probably a mistake, or None."""
    if getattr(variable, "unit", None) == "rad" and isinstance(value, (int, float)) and abs(value) > 2 * math.pi:
        return (f"{variable.name} = {value!r} rad is more than one turn (2 pi = 6.283 rad); did you give degrees? "
                f"{value!r} deg is {math.radians(value):.6g} rad")
    return None
