"""The headless OpenGL context every renderer of the project draws in (EGL standalone, Mesa
llvmpipe without a GPU), and why there is none when tests must skip."""


def create_context():
    """A headless OpenGL context (EGL first, then the platform default)."""
    import moderngl

    errors = []
    for kwargs in ({"backend": "egl"}, {}):
        try:
            return moderngl.create_standalone_context(require=330, **kwargs)
        except Exception as exc:  # no EGL / no driver: try the next one
            errors.append(f"{kwargs or 'default'}: {exc}")
    raise RuntimeError("cannot create a headless OpenGL 3.3 context (" + "; ".join(errors) + ")")


def gl_unavailable_reason() -> str | None:
    """None when a headless GL context can be made, else why not (for test skips)."""
    try:
        ctx = create_context()
    except Exception as exc:
        return str(exc)
    ctx.release()
    return None
