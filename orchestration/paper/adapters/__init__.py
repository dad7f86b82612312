"""The slave scripts of the two paper FMUs: FMI declarations of the models, no physics."""
