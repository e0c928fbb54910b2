"""What a calibration produces and is judged by: results folder, calibration and ground-truth files, metrics."""
