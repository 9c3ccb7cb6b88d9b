"""Where config files are found: paths, package://<pkg>/<path> references and the bare
names of the configs installed with cctm_model."""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import ConfigError
from ._fields import NAME_TOKEN

__all__ = ["CONFIG_DIRS", "PACKAGE_PREFIX", "package_share", "installed_configs", "resolve_config"]

#: Where the installed share directory of cctm_model keeps each kind of config, by bare name.
CONFIG_DIRS = {"arm": "config/arms", "muscle": "config"}
PACKAGE_PREFIX = "package://"
_OWN_PACKAGE = "cctm_model"


def package_share(package: str) -> Path:
    """share/<package> of an installed ROS package, from the ament index on AMENT_PREFIX_PATH
    (ament_index_python, pure Python: no ROS graph). LookupError saying why when not found."""
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    except ImportError:
        raise LookupError("ament_index_python is not installed (it finds installed ROS packages)") from None
    try:
        return Path(get_package_share_directory(package))
    except PackageNotFoundError:
        pass
    except OSError:  # AMENT_PREFIX_PATH unset
        pass
    where = os.environ.get("AMENT_PREFIX_PATH")
    hint = (
        f"AMENT_PREFIX_PATH={where}"
        if where
        else "AMENT_PREFIX_PATH is not set; source env.sh or install/setup.bash"
    )
    raise LookupError(f"ROS package {package!r} is not installed ({hint})")


def installed_configs(kind: str = "arm") -> list[str]:
    """The bare names of the configs of ``kind`` ("arm" or "muscle") installed with cctm_model
    (share/cctm_model/config/arms/*.yaml, share/cctm_model/config/*.yaml); [] when it is not
    installed."""
    try:
        folder = package_share(_OWN_PACKAGE) / CONFIG_DIRS[kind]
    except LookupError:
        return []
    return sorted(p.stem for p in folder.glob("*.yaml"))


def resolve_config(ref: str | Path, kind: str = "arm", base_dir: str | Path | None = None) -> Path:
    """The file a config reference names. ``ref`` is one of:

    - ``package://<pkg>/<path>``: <path> inside the installed share directory of ROS package
      <pkg>, e.g. package://cctm_model/config/arms/helical_50mm.yaml;
    - a bare name (one name token, no ``/`` and no suffix), e.g. ``helical_50mm``: the config
      of that name installed with cctm_model (share/cctm_model/config/arms/<name>.yaml for an
      arm, share/cctm_model/config/<name>.yaml for a muscle), unless a file of exactly that
      name exists (relative to ``base_dir``);
    - anything else (or a Path): a file path, relative to ``base_dir`` (default: the working
      directory). It is returned as is; reading it reports a missing file.

    ConfigError (source: ``ref``, field ``<file>``) for a package or a named config that is
    not installed.
    """
    if kind not in CONFIG_DIRS:
        raise ValueError(f"kind must be one of {', '.join(CONFIG_DIRS)}, got {kind!r}")
    base = Path(base_dir) if base_dir is not None else None
    if isinstance(ref, Path):
        return ref if base is None or ref.is_absolute() else base / ref
    if not isinstance(ref, str):
        raise ConfigError(
            repr(ref),
            "<file>",
            f"must be a path, package://<package>/<path> or a name, got {type(ref).__name__}",
        )
    if ref.startswith(PACKAGE_PREFIX):
        package, _, inside = ref[len(PACKAGE_PREFIX) :].partition("/")
        if not package or not inside.strip("/"):
            raise ConfigError(ref, "<file>", "must be package://<package>/<path inside its share directory>")
        try:
            path = package_share(package) / inside
        except LookupError as e:
            raise ConfigError(ref, "<file>", str(e)) from None
        if not path.is_file():
            raise ConfigError(ref, "<file>", f"{path} does not exist")
        return path
    path = Path(ref) if base is None or Path(ref).is_absolute() else base / ref
    if NAME_TOKEN.fullmatch(ref) and not path.is_file():
        try:
            folder = package_share(_OWN_PACKAGE) / CONFIG_DIRS[kind]
        except LookupError as e:
            raise ConfigError(
                ref, "<file>", f"no file of this name, and no installed {kind} config: {e}"
            ) from None
        named = folder / f"{ref}.yaml"
        if not named.is_file():
            names = installed_configs(kind)
            raise ConfigError(
                ref,
                "<file>",
                f"no file of this name and no installed {kind} config {ref!r} in {folder} "
                f"(installed: {', '.join(names) or 'none'})",
            )
        return named
    return path
