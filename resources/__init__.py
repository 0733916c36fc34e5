"""Package data: GLSL shaders, ONNX models, icons."""
