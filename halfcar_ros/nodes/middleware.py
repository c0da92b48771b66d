"""The DDS set-up every halfcar_ros process applies before ``rclpy.init``, and the removal of the
shared-memory segments that killed processes leave behind.

Fast DDS reads its XML profiles once per process, when its participant factory is first used
(at ``rclpy.init``), from the file named by ``FASTRTPS_DEFAULT_PROFILES_FILE`` (Fast DDS 2.x, the
one of ROS 2 Jazzy; ``FASTDDS_DEFAULT_PROFILES_FILE`` in 3.x).  :func:`use_halfcar_dds_profile`
points that variable at :data:`PROFILES_FILE` (a 50 ms writer heartbeat; the file says why) unless
the user has set either variable, in which case the user's file wins and nothing is changed.
With our file it also sets ``RMW_FASTRTPS_USE_QOS_FROM_XML=1``: without it rmw_fastrtps overrides
the file's history memory policy, publish mode and data sharing with its own (:func:`profile_env`).
"""

from __future__ import annotations

import fcntl
import os
import re
import time
import xml.etree.ElementTree as ET
from collections.abc import MutableMapping
from dataclasses import dataclass
from pathlib import Path

#: The profile shipped with the package (installed next to this module).
PROFILES_FILE = Path(__file__).with_name("fastdds_profiles.xml")
#: The variables Fast DDS 2.x and 3.x read the default profiles file from.
PROFILES_ENV = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")
#: rmw_fastrtps's switch to take the history memory policy, publish mode and data sharing from the
#: profiles file (otherwise it sets PREALLOCATED_WITH_REALLOC, its publication mode and no data sharing).
QOS_FROM_XML_ENV = "RMW_FASTRTPS_USE_QOS_FROM_XML"


def profile_env(path: Path | str) -> dict[str, str]:
    """The variables that make a process use halfcar_ros's profiles file ``path`` (every policy it sets).

    The file's DYNAMIC_REUSABLE history memory takes effect only with :data:`QOS_FROM_XML_ENV`; the
    file also sets what rmw_fastrtps would (synchronous publishing, no data sharing, reallocating
    discovery histories), so nothing else changes.
    """
    return {**dict.fromkeys(PROFILES_ENV, str(path)), QOS_FROM_XML_ENV: "1"}


def use_halfcar_dds_profile(env: MutableMapping[str, str] | None = None) -> str:
    """Point Fast DDS at :data:`PROFILES_FILE` unless a profiles file is already configured.

    Returns the profiles file in effect (the user's, or ours), for the node's start-up report.
    ``env`` defaults to ``os.environ``; call this before ``rclpy.init`` in the process.
    """
    target = os.environ if env is None else env
    for name in PROFILES_ENV:
        if target.get(name):
            return target[name]
    target.update(profile_env(PROFILES_FILE))
    return str(PROFILES_FILE)


#: Fast DDS's own max_samples, which a profiles file without one leaves in place.
FASTDDS_DEFAULT_MAX_SAMPLES = 5000


def profile_limit_warning(path: str, needed: int) -> str | None:
    """One line if the profiles file at ``path`` (a user's) keeps histories below ``needed`` samples.

    Fast DDS caps every history at the default writer / reader profile's ``max_samples`` (5000
    when it is not set), whatever the history depth; the graph's lockstep histories are 10000 deep.
    None for our own profile and for a file whose default profiles allow ``needed``.
    """
    if Path(path).resolve() == PROFILES_FILE.resolve():
        return None
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        return f"FASTRTPS_DEFAULT_PROFILES_FILE {path}: not readable as XML ({exc}); Fast DDS may ignore it"
    for kinds in (("data_writer", "publisher"), ("data_reader", "subscriber")):
        defaults = [
            element
            for element in root.iter()
            if element.tag.rsplit("}", 1)[-1] in kinds and element.get("is_default_profile") == "true"
        ]
        limits = [
            int(text)
            for element in defaults
            for item in element.iter()
            if item.tag.rsplit("}", 1)[-1] == "max_samples" and (text := (item.text or "").strip()).isdigit()
        ]
        value = max(limits) if limits else FASTDDS_DEFAULT_MAX_SAMPLES
        if value < needed:
            return (
                f"FASTRTPS_DEFAULT_PROFILES_FILE {path}: the default {kinds[0]} profile allows {value} samples "
                f"per history{'' if limits else ' (max_samples not set: Fast DDS default)'}, the graph's "
                f"histories are {needed} deep: a reader that far behind loses the newest messages, and a "
                "lockstep run past 5000 steps stalls on its road preload; set max_samples >= "
                f"{needed} (see {PROFILES_FILE.name})"
            )
    return None


#: Where Fast DDS keeps its shared-memory transport's files on Linux.
SHM_DIR = Path("/dev/shm")
#: A segment's lock file: ``fastrtps_<16 hex digits>_el``; the segment is the same name without ``_el``.
_SEGMENT_LOCK = re.compile(r"^fastrtps_[0-9a-z]{16}_el$")
#: A lock file younger than this is left alone [s]: its process may be between creating and locking it.
ZOMBIE_MIN_AGE_S = 2.0


@dataclass(frozen=True)
class ShmCleanup:
    """What :func:`remove_zombie_segments` found: removed segments (and their bytes), segments in use."""

    removed: int
    freed_bytes: int
    in_use: int


def remove_zombie_segments(shm_dir: Path = SHM_DIR, min_age_s: float = ZOMBIE_MIN_AGE_S) -> ShmCleanup:
    """Remove the Fast DDS shared-memory segments whose owner process has died.

    Each process's segment ``fastrtps_<id>`` (~0.5 MB) has a lock file ``fastrtps_<id>_el`` that the
    process holds (``flock``) while it lives; a clean exit removes both, a SIGKILL leaves both.
    A segment is a zombie when its lock can be taken and the lock file is older than
    ``min_age_s``.  Only segments are removed: the port files (``fastrtps_port<N>``) are shared by
    the participants of a domain and reused, so they do not pile up.  The test is Fast DDS's own
    (``fastdds shm clean``).
    """
    removed = freed = in_use = 0
    try:
        names = os.listdir(shm_dir)
    except OSError:
        return ShmCleanup(0, 0, 0)
    now = time.time()
    for name in names:
        if not _SEGMENT_LOCK.match(name):
            continue
        lock_path = shm_dir / name
        segment_path = shm_dir / name[: -len("_el")]
        try:
            with lock_path.open("ab") as lock:
                if now - os.fstat(lock.fileno()).st_mtime < min_age_s:
                    in_use += 1
                    continue
                try:
                    fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except OSError:
                    in_use += 1  # its process holds it
                    continue
                size = segment_path.stat().st_size if segment_path.exists() else 0
                segment_path.unlink(missing_ok=True)
                lock_path.unlink(missing_ok=True)  # still locked by us: no process can take it meanwhile
        except OSError:
            continue  # vanished meanwhile, or not ours to remove
        removed += 1
        freed += size
    return ShmCleanup(removed, freed, in_use)
