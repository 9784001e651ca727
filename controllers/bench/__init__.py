"""``rrc bench``: speed and behaviour of every controller, measured side by side."""
