"""Built-in presets (``presets/*.yaml``) and sample heightmaps (``heightmaps/``)."""
