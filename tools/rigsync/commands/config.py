"""`rigsync config check`: before a field day, every installed unit's command line, as systemd would build it from
/etc/default/rigsync, checked by its own service (`--check-config`), and the files in /etc/rigsync with them."""
from __future__ import annotations

import argparse
import glob
import os
import re
import shlex
import subprocess
import sys

UNIT_DIRS = ("/etc/systemd/system", "/usr/lib/systemd/system", "/usr/local/lib/systemd/system", "/lib/systemd/system")
_VAR = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)\}|\$([A-Za-z_][A-Za-z0-9_]*)")


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser("config", help="check the appliance's configuration (/etc/rigsync, /etc/default/rigsync)",
                              description="Checks the installed rigsync units with their services' own parsers: "
                                          "each unit's ExecStart, with the environment systemd would give it "
                                          "(Environment=, then EnvironmentFile=), is run with --check-config. "
                                          "Errors name the file and line. Exit 0: all good; 1: something is wrong.")
    sub = p.add_subparsers(dest="config_command", metavar="ACTION")
    c = sub.add_parser("check", help="check every unit's options and the files they read")
    c.add_argument("--root", default="/", help="the installed system's root (a DESTDIR or a mounted image; default /)")
    c.add_argument("--unitdir", help="where the rigsync units are (default: the first of "
                                     f"{', '.join(UNIT_DIRS)} that holds rigsync.target, under --root)")
    c.add_argument("--timeout", type=float, default=30.0, help="seconds each service may take to check (default 30)")
    c.set_defaults(func=run)
    p.set_defaults(func=lambda a: (p.print_help(), 2)[1])
    return p


class Problem(Exception):
    pass


# ---- the --check-config of the Python services (rigsync web, rigsync record)
def add_check_option(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument("--check-config", action="store_true",
                   help=f"check {what} and exit: 0 and 'configuration ok', or 2 and what is wrong "
                        "(rigsync config check)")


def lcm_problems(url: str) -> list[str]:
    """[] when an LCM provider starts on url, else why not."""
    import lcm
    try:
        lcm.LCM(url)
    except Exception as e:
        return [f"--lcm '{url}': cannot start LCM ({e})"]
    return []


def report_check(service: str, bad: list[str], folder: str | None = None) -> int:
    """Prints the problems (stderr) or 'configuration ok' (a folder not made yet is noted); the exit code."""
    for b in bad:
        print(f"{service}: {b}", file=sys.stderr)
    if not bad:
        there = "" if folder is None or os.path.isdir(folder) else f" ({folder} not there yet: made at start)"
        print(f"{service}: configuration ok{there}")
    return 2 if bad else 0


def read_env_file(path: str) -> dict[str, tuple[str, int]]:
    """KEY=VALUE lines as systemd's EnvironmentFile= reads them: name -> (value, line number); Problem names a line."""
    out = {}
    with open(path, encoding="utf-8", errors="replace") as f:
        for n, raw in enumerate(f, 1):
            line = raw.strip()
            if not line or line.startswith(("#", ";")):
                continue
            m = re.fullmatch(r"(?:export\s+)?([A-Za-z_][A-Za-z0-9_]*)\s*=\s*(.*)", line)
            if not m:
                raise Problem(f"{path}:{n}: not a KEY=VALUE line: {line!r}")
            key, val = m.groups()
            try:
                words = shlex.split(val, comments=True) if val else []
            except ValueError as e:
                raise Problem(f"{path}:{n}: {key}: {e} in {val!r}") from None
            out[key] = (" ".join(words), n)
    return out


def read_unit(path: str) -> dict[str, list[str]]:
    """The [Service] settings of a unit file (continuation lines joined), each key's values in order."""
    out: dict[str, list[str]] = {}
    section = None
    with open(path) as f:
        text = f.read().replace("\\\n", " ")
    for line in text.splitlines():
        line = line.strip()
        if not line or line.startswith(("#", ";")):
            continue
        if line.startswith("["):
            section = line.strip("[]")
            continue
        if section == "Service" and "=" in line:
            k, _, v = line.partition("=")
            out.setdefault(k.strip(), []).append(v.strip())
    return out


def unit_environment(settings: dict[str, list[str]], root: str, files: dict[str, dict]) -> tuple[dict, dict]:
    """(env, origin) as systemd builds it: Environment= lines, then EnvironmentFile= (which override them).
    origin maps a variable to 'file:line' where its value came from."""
    env, origin = {}, {}
    for line in settings.get("Environment", []):
        for word in shlex.split(line):
            k, _, v = word.partition("=")
            env[k], origin[k] = v, "the unit's Environment="
    for spec in settings.get("EnvironmentFile", []):
        optional = spec.startswith("-")
        path = spec.lstrip("-")
        real = os.path.join(root, path.lstrip("/"))
        if real not in files:
            if not os.path.exists(real):
                if optional:
                    continue
                raise Problem(f"{path}: missing (EnvironmentFile= without '-')")
            files[real] = read_env_file(real)
        for k, (v, n) in files[real].items():
            env[k], origin[k] = v, f"{path}:{n}"
    return env, origin


def expand_command(line: str, env: dict[str, str], used_split: set[str] | None = None) -> tuple[list[str], set[str]]:
    """ExecStart= as systemd expands it: `${VAR}` inside a word, `$VAR` alone splits into words, `%%` is `%`.
    Returns the argv and the variables used inside words (`${VAR}`: empty, they leave an empty or cut argument;
    a lone `$VAR` may be empty, it then adds no word); used_split collects the lone ones."""
    used = set()
    used_split = set() if used_split is None else used_split
    line = line.lstrip("-@:+!")
    argv = []
    for word in shlex.split(line):
        word = word.replace("%%", "%")
        m = re.fullmatch(r"\$([A-Za-z_][A-Za-z0-9_]*)", word)
        if m:
            used_split.add(m.group(1))
            argv.extend(env.get(m.group(1), "").split())
            continue

        def sub(mm: re.Match) -> str:
            name = mm.group(1) or mm.group(2)
            used.add(name)
            return env.get(name, "")
        argv.append(_VAR.sub(sub, word))
    return argv, used


def rooted(argv: list[str], root: str) -> list[str]:
    """Paths of the installed system (the program, /etc and /usr files) under root; devices stay as they are."""
    if root in ("", "/"):
        return argv
    out = []
    for i, a in enumerate(argv):
        cand = os.path.join(root, a.lstrip("/")) if a.startswith("/") and not a.startswith("/dev/") else None
        out.append(cand if cand and (i == 0 or os.path.exists(cand) or a.startswith("/etc/")) else a)
    return out


def check_command(unit: str, argv: list[str], env: dict[str, str], timeout: float, root: str = "/") -> tuple[bool, str]:
    prog = os.path.basename(argv[0]) if argv else ""
    if prog == "rigsync-lcm-local":
        cmd = [argv[0], "check"]
    else:
        cmd = argv + ["--check-config"]
    full = dict(os.environ)
    full.update(env)
    if prog == "rigsync" and root not in ("", "/"):
        # the installed CLI's package and types, not this one's
        full["PYTHONPATH"] = os.path.join(root, "usr/lib/rigsync/python")
        full["RIGSYNC_TYPES_DIR"] = os.path.join(root, "usr/share/rigsync/python/rigsync")
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=full)
    except FileNotFoundError:
        return False, f"{argv[0]}: not installed"
    except subprocess.TimeoutExpired:
        return False, f"{' '.join(cmd)}: no answer in {timeout:.0f} s"
    text = "\n".join(x for x in (r.stderr.strip(), r.stdout.strip()) if x)
    text = "\n".join(l for l in text.splitlines() if "LCM UDP receive buffer size" not in l and
                     "is smaller than reqested" not in l and "multicast-setup.html" not in l and l.strip("* "))
    return r.returncode == 0, text


def find_unitdir(root: str) -> str:
    for d in UNIT_DIRS:
        real = os.path.join(root, d.lstrip("/"))
        if os.path.exists(os.path.join(real, "rigsync.target")):
            return real
    raise Problem(f"no rigsync units under {root} (looked in {', '.join(UNIT_DIRS)}): is rigsync installed?")


def check_all(root: str, unitdir: str | None, timeout: float, out=sys.stdout) -> int:
    """Prints one line per unit (ok / FAIL and why) and the problems; returns the number of problems."""
    problems = 0

    def fail(msg: str) -> None:
        nonlocal problems
        problems += 1
        print(f"  FAIL {msg}", file=out)

    try:
        unitdir = unitdir or find_unitdir(root)
    except Problem as e:
        fail(str(e))
        return problems
    files: dict[str, dict] = {}
    used_vars: set[str] = set()
    read_files: set[str] = set()
    units = sorted(glob.glob(os.path.join(unitdir, "rigsync-*.service")))
    if not units:
        fail(f"{unitdir}: no rigsync-*.service units")
    for path in units:
        unit = os.path.basename(path)
        s = read_unit(path)
        try:
            env, origin = unit_environment(s, root, files)
        except Problem as e:
            fail(f"{unit}: {e}")
            continue
        for line in s.get("ExecStart", []):
            split: set[str] = set()
            argv, used = expand_command(line, env, split)
            used_vars |= used | split
            for v in sorted(used):
                if not env.get(v):
                    fail(f"{unit}: ${{{v}}} is empty or unset ({origin.get(v, 'set nowhere')}); ExecStart={line}")
            argv = rooted(argv, root)
            read_files |= {a for a in argv if a.startswith(os.path.join(root, "etc"))}
            ok, why = check_command(unit, argv, env, timeout, root)
            if ok:
                print(f"  ok   {unit}" + (f": {why.splitlines()[-1]}" if why else ""), file=out)
                continue
            fail(f"{unit}: {os.path.basename(argv[0])} rejects its configuration:")
            for w in why.splitlines():
                print(f"         {w}", file=out)
            for v in sorted(used | split):
                if v in origin and origin[v] != "the unit's Environment=":
                    print(f"         (${{{v}}} = {env.get(v)!r} from {origin[v]})", file=out)
    # the settings files: every RIGSYNC_ variable is read by some unit (a typo is not silently ignored)
    for real, vals in sorted(files.items()):
        shown = "/" + os.path.relpath(real, root) if root not in ("", "/") else real
        for k, (v, n) in sorted(vals.items(), key=lambda kv: kv[1][1]):
            if k.startswith("RIGSYNC_") and k not in used_vars and k not in ("RIGSYNC_LCM_LAN",):
                fail(f"{shown}:{n}: {k} is read by no unit (a typo? known: {', '.join(sorted(used_vars))})")
    etc = os.path.join(root, "etc", "rigsync")
    for f in sorted(glob.glob(os.path.join(etc, "*.yaml"))):
        if f not in read_files:
            print(f"  note /etc/rigsync/{os.path.basename(f)} is read by no unit", file=out)
    return problems


def run(args: argparse.Namespace) -> int:
    print(f"rigsync config check: {args.root}")
    n = check_all(args.root, args.unitdir, args.timeout)
    print("configuration ok" if n == 0 else f"{n} problem(s): the rig would not start as configured")
    return 0 if n == 0 else 1
