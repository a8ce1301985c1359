"""Where datasets come from; each writes the dataset format (`scemos_jax.dataset`).

- `procedural`: the procedural world, rooms with furniture and the motions in them (`scemos synth`).
- `importers`: other datasets turned into the format (TRUMANS, a folder of your own joints).
"""
