"""Files: result folders, scenes.json, the Skybrush and CSV exports, and writing atomically."""
