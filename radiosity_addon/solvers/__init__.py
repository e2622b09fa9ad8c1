"""Solving the radiosity equation on the elements: progressive shooting and the gathers that may take over.
May import settings, geometry, elements and transport."""
