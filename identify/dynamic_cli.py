"""``frictune identify dynamic``."""


def register(app):
    pass
