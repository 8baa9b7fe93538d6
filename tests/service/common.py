"""Constants shared by the service tests."""
KEYS = {"alice": "alice-key-0123456789", "bob": "bob-key-9876543210", "carol": "carol-key-42",
        "dave": "dave-key-7"}

SPHERE = {"box": {"min": [0, 0, 0], "max": [1, 1, 1]},
          "shape": {"sphere": {"center": [0.5, 0.5, 0.5], "radius": 0.3}}}
SMALL = {"h_max": 0.25, "h_min": 0.1}
