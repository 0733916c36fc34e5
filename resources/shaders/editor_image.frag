// The image's texture holds its rows top first: texture row 0 is the top of the rectangle.
uniform sampler2D image;
in vec2 v_uv;
out vec4 colour;

void main() {
    colour = vec4(texture(image, v_uv).rgb, 1.0);
}
