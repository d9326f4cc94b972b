"""Shared output helpers of the bench scripts: an aligned figure table on stdout, and the optional JSON file."""
import json


def print_table(title, rows):
    """rows: (label, value text) pairs, printed under the title with the labels aligned."""
    w = max(len(r[0]) for r in rows)
    print(title)
    for k, v in rows:
        print(f'  {k:<{w}}  {v}')


def write_json(path, res):
    """Write the figures to ``path`` when one was given (``--json FILE``)."""
    if path:
        with open(path, 'w') as fh:
            json.dump(res, fh, indent=2)
