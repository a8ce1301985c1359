"""Importers that turn other datasets into the project's format (docs/dataset_format.md).

- `trumans`: the TRUMANS release (docs/trumans.md), `import_trumans(src, out, ...)`.
- `joints_folder`: a folder of your own world joints (docs/import_joints.md), `import_joints(src, out, ...)`.
- `restricted_unpickle`: the only way this project reads a pickle (TRUMANS object poses).
"""
