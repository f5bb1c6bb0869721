"""Task-side models that are not physics: surgeon command profiles, reward terms."""
