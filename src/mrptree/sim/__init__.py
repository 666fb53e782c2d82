"""The world simulator: true dynamics with wind, noisy filtered measurements, metrics."""
