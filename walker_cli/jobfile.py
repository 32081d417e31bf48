"""The TOML job file of `bake_cli.py batch`: read, checked whole, and turned into bake command lines.

Its fields are the bake's options (walker_cli/options.py) by their parsed names; [defaults] hold for
every entry, an entry's own fields win over them, and a [[crowd]] entry's walkers each give their own.
"""

import json
import os
import tomllib

from walker_addon.choices import action_name
from walker_addon.core.pose import ROLES
from walker_cli import crowds, export
from walker_cli.options import BY_DEST, OUTPUTS, WALKER_OPTIONS, InputError, paths
from walker_cli.task import Task

IN_A_JOB_FILE = {dest for dest, o in BY_DEST.items() if o.refused is None}


def load(path):
    """The tasks of a job file, in file order ([[job]] entries, then [[crowd]] entries), all checked.

    Raises InputError listing every error, each with its entry and field."""
    data = read(path)
    errors = [
        f"'{key}': unknown; a job file holds [defaults], [[job]] and [[crowd]] entries"
        for key in data.keys() - {"defaults", "job", "crowd"}
    ]
    raw_defaults = data.get("defaults", {})
    defaults = check_fields("[defaults]", raw_defaults, IN_A_JOB_FILE, errors)
    base = os.path.dirname(os.path.abspath(path))
    entries = []
    for kind in ("job", "crowd"):
        listed = data.get(kind, [])
        if not isinstance(listed, list):
            errors.append(f"'{kind}': must be [[{kind}]] entries")
            continue
        for k, table in enumerate(listed, 1):
            where = f"{kind} {k}"
            given = table if isinstance(table, dict) else {}
            own = {key: v for key, v in given.items() if key != "walkers"} if kind == "crowd" else table
            fields = {**defaults, **check_fields(where, own, IN_A_JOB_FILE, errors)}
            for key in ("blend", "out"):
                if key not in given and not (isinstance(raw_defaults, dict) and key in raw_defaults):
                    errors.append(f"{where}: field '{key}' is missing")
            walkers = check_walkers(where, given.get("walkers"), errors) if kind == "crowd" else None
            for key, value in fields.items():
                if BY_DEST[key].file:
                    files = [os.path.normpath(os.path.join(base, v)) for v in paths(value)]
                    fields[key] = files if BY_DEST[key].action == "append" else files[0]
            entries.append((where, fields, walkers))
    if not entries and not errors:
        errors.append(f"{path}: no [[job]] or [[crowd]] entries")
    errors += check_outputs(entries)
    clashes = (check_crowd(where, fields, walkers) for where, fields, walkers in entries if walkers)
    errors += [line for line in clashes if line is not None]
    if errors:
        raise InputError("\n".join(errors))
    return [task(where, fields, walkers) for where, fields, walkers in entries]


def read(path):
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except OSError as exc:
        raise InputError(f"{path}: cannot read the job file: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: not a TOML file: {exc}") from None


def check_value(option, value):
    """Why `value` does not suit `option`, or None."""
    if option.flag:
        return None if isinstance(value, bool) else f"must be true or false, not {value!r}"
    if option.action == "append":  # repeatable: a list of values (or one)
        files = paths(value)
        good = files and all(isinstance(v, str) for v in files)
        return None if good else f"must be a file name or a list of them, not {value!r}"
    kind = {int: (int,), float: (int, float)}.get(option.type, (str,))
    if isinstance(value, bool) or not isinstance(value, kind):
        what = {int: "an integer", float: "a number"}.get(option.type, "a string")
        return f"must be {what}, not {value!r}"
    if option.choices and value not in option.choices:
        return f"must be one of {', '.join(option.choices)}, not {value!r}"
    return None


def check_fields(where, table, allowed, errors):
    """Collect an entry's field errors; return its fields that are `allowed` options."""
    if not isinstance(table, dict):
        errors.append(f"{where}: must be a table, not {table!r}")
        return {}
    good = {}
    for key, value in table.items():
        option = BY_DEST.get(key)
        if option is not None and option.refused:
            errors.append(f"{where}: field '{key}' {option.refused}")
        elif key not in allowed:
            errors.append(
                f"{where}: field '{key}' is the crowd's, not one walker's"
                if option
                else f"{where}: unknown field '{key}'"
            )
        elif (why := check_value(option, value)) is not None:
            errors.append(f"{where}: field '{key}' {why}")
        else:
            good[key] = value
    return good


def check_walkers(where, walkers, errors):
    if not isinstance(walkers, list) or not walkers:
        errors.append(f"{where}: field 'walkers' must be a list of {{ armature = ..., path = ... }}, one per walker")
        return None
    good = []
    for k, walker in enumerate(walkers, 1):
        at = f"{where} walker {k}"
        fields = check_fields(at, walker, WALKER_OPTIONS, errors)
        if isinstance(walker, dict) and "armature" not in walker:
            errors.append(f"{at}: field 'armature' is missing")
        good.append(fields)
    return good


def check_crowd(where, fields, walkers):
    """A crowd's first clash, or None: the command line's crowd check (walker_cli/crowds.py) on what the
    job file says of each walker: its armature, the Action it writes (its action_name, else the crowd's,
    else <armature>_walk) and the walks it names. What only the .blend tells (an armature's saved Action
    name, walks found by name) the bake checks when the job runs."""
    if any("armature" not in w for w in walkers):  # a walker without one has its error already
        return None
    known = []
    for walker in walkers:
        given = {**fields, **walker}
        name = given.get("action_name")
        known.append(
            crowds.Walker(
                given["armature"],
                action_name(name, given["armature"]),
                "action_name" if name else crowds.BY_DEFAULT,
                {role: given[role] for role in ROLES if role in given},
            )
        )
    return crowds.clash(known, f"{where}: ", "walker")


def check_outputs(entries):
    """No two entries write one file, and none writes any entry's input."""
    errors, writers = [], {}
    inputs = {fields.get("blend") for _, fields, _ in entries}
    for where, fields, _ in entries:
        unknown = filter(None, map(export.format_error, fields.get("export", ())))
        errors += [f"{where}: field 'export' {why}" for why in unknown]
        for key, target in ((dest, target) for dest in OUTPUTS for target in paths(fields.get(dest))):
            if target in inputs:
                errors.append(
                    f"{where}: field '{key}' '{target}' is an input .blend of this job file; inputs are never written"
                )
            elif target in writers:
                errors.append(f"{where}: field '{key}' '{target}' is written by {writers[target]} too")
            writers.setdefault(target, f"{where} ({key})")
    return errors


def task(where, fields, walkers):
    """The entry's bake command line (--report is the runner's)."""
    argv = [word for key, value in fields.items() if key != "report" for word in _words(BY_DEST[key], value)]
    if walkers is not None:
        argv.append("--walkers=" + json.dumps(walkers, ensure_ascii=False))
    outputs = tuple(path for key in OUTPUTS for path in paths(fields.get(key)))
    return Task(where, fields["out"], fields.get("report"), argv, outputs)


def _words(option, value):
    """A field's command-line words. A feature's switch-off flag (--no-foot-ik, field foot_ik) is passed
    when the field is false, any other flag when it is true; a flag not passed leaves the armature's
    saved setting."""
    if not option.flag:
        return [f"{option.name}={v}" for v in paths(value)]
    return [option.name] if value is (option.action != "store_false") else []
