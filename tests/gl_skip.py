"""`@gl`: skip a test with the reason when no headless OpenGL 3.3 context can be created."""
import pytest


def _gl_reason():
    try:
        from panocomp.engine.gl_context import gl_unavailable_reason
    except Exception as exc:  # pragma: no cover
        return str(exc)
    return gl_unavailable_reason()


GL_REASON = _gl_reason()
gl = pytest.mark.skipif(GL_REASON is not None, reason=f"no headless OpenGL 3.3 context: {GL_REASON}")
