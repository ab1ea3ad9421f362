"""Packaging detail pyproject.toml cannot express: the built scenes under the top-level
``datasets/`` folder ship inside the wheel as ``meshmimic_envs/_datasets`` (so
``gymnasium.make("MeshMimic-CB2-v0")`` works after a plain ``pip install``), and the committed
policy bundles under ``assets/policies`` as ``meshmimic_envs._policies`` (``meshmimic export``
rolls them out); an editable install reads both in place."""

from setuptools import find_packages, setup

setup(
    packages=find_packages(include=["meshmimic_envs*"])
    + ["meshmimic_envs._datasets", "meshmimic_envs._policies"],
    package_dir={
        "meshmimic_envs._datasets": "datasets",
        "meshmimic_envs._policies": "assets/policies",
    },
    package_data={
        "meshmimic_envs": ["py.typed"],
        "meshmimic_envs._datasets": ["**/*"],
        "meshmimic_envs._policies": ["**/*"],
    },
)
