"""Frozen encoders in Flax Linen that load published Hugging Face checkpoints.

- `t5`, `bert`, `dinov2`: `load(path) -> (module, params)`; `module.apply({"params": params}, ...)`
  returns the last hidden state.
- `text.load_text_encoder(kind, path)`: strings -> (features (B, L, D), mask (B, L)).
- `image.load_image_encoder(path)`: uint8 images -> 7×7 pooled DINOv2 patch features (B, 49, D).
- `checkpoint`: safetensors folders and the key-mapping tables; `bicubic`, `pooling`: torch-exact
  resizing and pooling.
"""
