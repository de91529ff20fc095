"""Deprecated: the records moved to :mod:`sufia.records` (a leaf package). This re-export keeps
imports of ``sufia.store.records`` working for one release, so branches written against 0.1.0
merge; new code imports ``sufia.records``. It will be removed in 0.3."""

from sufia.records import *  # noqa: F403
from sufia.records import __all__  # noqa: F401
from sufia.records.names import FORMAT_VERSION as RECORD_SCHEMA_VERSION  # noqa: F401
