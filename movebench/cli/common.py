"""Flag parsers shared by several subcommands."""

from __future__ import annotations

from movebench.envs.constants import ENV_IDS, ENV_SUFFIXES


def parse_env_ids(spec: str, flag: str = "--envs") -> list[str]:
    """``'all'`` or comma-separated names (``MovingHard`` or full ids) -> MoveBench env ids;
    an unknown name exits with a message naming ``flag``."""
    if spec == "all":
        return list(ENV_IDS)
    out = []
    for part in (p.strip() for p in spec.split(",") if p.strip()):
        env_id = part if part.startswith("MoveBench-") else f"MoveBench-{part}-v1"
        if env_id not in ENV_IDS:
            raise SystemExit(f"{flag}: unknown environment {part!r}; use 'all' or names from {list(ENV_SUFFIXES)}")
        out.append(env_id)
    return out
