"""The local metric's loss and the planners on Table 1's table layout from
images (10 000 frames, seed 0, today's Φ), from `experiments.beyond`
folders under ROOT (default: runs/ beside this file) named after the loss:
the four-rooms script's table for column table_image.

  python table.py [ROOT] > table.md
"""
import importlib.util
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))


def main(argv):
  spec = importlib.util.spec_from_file_location(
      "four_rooms_table",
      os.path.join(HERE, "..", "four_rooms_image", "table.py"))
  module = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(module)
  module.main(argv, here=HERE, column="table_image")


if __name__ == "__main__":
  main(sys.argv)
