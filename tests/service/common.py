"""Constants shared by the service tests."""
from tests.support.specs import SPHERE  # noqa: F401  (re-exported for the service tests)

KEYS = {"alice": "alice-key-0123456789", "bob": "bob-key-9876543210", "carol": "carol-key-42",
        "dave": "dave-key-7", "erin": "erin-key-50-uploads"}

SMALL = {"h_max": 0.25, "h_min": 0.1}
