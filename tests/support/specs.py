"""Inputs shared by the end-to-end tests."""

#: the sphere of docs/design.md §3's example in the unit box
SPHERE = {"box": {"min": [0, 0, 0], "max": [1, 1, 1]},
          "shape": {"sphere": {"center": [0.5, 0.5, 0.5], "radius": 0.3}}}
