"""Package layout only (metadata lives in pyproject.toml).

The experiment configs stay in the top-level `experiments/` folder, where users read and copy
them, and ship inside the package as `scemos_jax.experiments`, so that `--config tokenizer:tiny`
works from any folder after a plain `pip install`. pyproject.toml alone cannot map one extra
package onto a folder outside `src/` next to the discovered ones. The pretrained releases
(`src/scemos_jax/weights/NAME/`, read by `--weights NAME`) ship as package data.
"""

from setuptools import find_namespace_packages, find_packages, setup

setup(
    # the release folders are listed as (namespace) packages only so that setuptools ships their data
    packages=find_packages("src") + ["scemos_jax.experiments"]
    + find_namespace_packages("src", include=["scemos_jax.weights.*"]),
    package_dir={"": "src", "scemos_jax.experiments": "experiments"},
    package_data={"scemos_jax": ["weights/*/*", "weights/*/a1/*"]},
)
