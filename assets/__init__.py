"""Bundled MJCF models, shipped in the wheel as the package ``bgcb_jax.assets``.

The source tree keeps them here, at the top level; ``bgcb_jax.config.resolve_model_path``
finds ``assets/arm9.xml`` in the installed package or, from a source checkout, in this folder.
"""
