"""MJCF models (``assets/``) and the physics queries that go with them."""
