"""Names and versions of a store's on-disk layout, apart from the code that reads it, so that the lean
`trial ls` path (store/listing.py) can check them without importing SQLAlchemy or pydantic."""

MARKER = "sufia-store.json"
STORE_FORMAT = "sufia-store"
STORE_VERSION = 1
INDEX_FILE = "index.sqlite"
TRIALS_DIR = "trials"
INDEX_URL_ENV = "SUFIA_INDEX_URL"
INDEX_SCHEMA_VERSION = 5  # bump when the index tables change: older indexes are rebuilt from the files on open
