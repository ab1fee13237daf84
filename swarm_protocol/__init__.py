"""The shared leaf: parameter validation now; key expressions, messages and codec later.

Every other package may import this one; it imports none of them.
"""
