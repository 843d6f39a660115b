"""The local metric's loss and the planners on Table 1's table and c_maze
layouts (and open_room) from images (10 000 frames, seeds 0-2, today's Φ), from
`experiments.beyond` folders under ROOT (default: runs/ beside this file)
named after the loss: the four-rooms script's table, once per column.

  python table.py [ROOT] > table.md
"""
import importlib.util
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
COLUMNS = ("table_image", "c_maze_image", "open_room_image")


def main(argv):
  spec = importlib.util.spec_from_file_location(
      "four_rooms_table",
      os.path.join(HERE, "..", "four_rooms_image", "table.py"))
  module = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(module)
  for column in COLUMNS:
    print(f"### {column}\n")
    module.main(argv, here=HERE, column=column)
    print()


if __name__ == "__main__":
  main(sys.argv)
