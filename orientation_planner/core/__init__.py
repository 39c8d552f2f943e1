"""The planning core: numpy and scipy only, the paper's mathematics and everything that plans."""
