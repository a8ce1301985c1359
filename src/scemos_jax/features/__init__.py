"""What the models read, computed once from a dataset: the feature cache (`cache`, built by `prepare`
in resumable `chunked` parts), training windows at the model rate (`windows`), planner rows
(`planner_samples`), per-example loaders over the cache (`loaders`) and the read side of a
tokenizer's stored tokens (`token_store`). See docs/pipeline.md."""
