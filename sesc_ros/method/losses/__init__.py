"""SESC losses: photometric (SSIM + L1), view synthesis (temporal, spatial), smoothness, pose consistency."""
