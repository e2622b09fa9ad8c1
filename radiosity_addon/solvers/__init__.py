"""Solving the radiosity equation on the elements: their form factors, progressive shooting and the gathers that may
take over. May import settings, geometry, elements and transport."""
