"""PyBullet YouBot recorder."""
