"""viploco: VIP-Loco (visually guided infinite-horizon planning) for legged robots on MuJoCo MJX."""

__version__ = "0.1.0"
