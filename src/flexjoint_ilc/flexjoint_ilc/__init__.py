"""Iterative learning control: laws, bag recorder, trainer, learning campaigns (seed ch. 8-10)."""
