in vec4 v_colour;
out vec4 colour;

void main() {
    colour = vec4(v_colour.rgb * v_colour.a, v_colour.a);   // premultiplied
}
