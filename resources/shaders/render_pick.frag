// The id pass (GPU picking, selection masks): every fragment of an object writes its index + 1.
uniform int object_id;
out int out_id;

void main() {
    out_id = object_id + 1;
}
