"""``frictune identify static``."""


def register(app):
    pass
