#version 430 core
// Foveated resolution, the periphery's minor blur, first half, at the periphery's own (low)
// resolution: one bilinear tap at the corner of four texels, i.e. the 2x2 box
// A[i, j] = mean(f[i..i+1, j..j+1]) (edges clamped), which stands at the position of that
// corner, half a texel up and right of texel (i, j). The upsampling (composite.frag) samples A
// half a texel back, so the two together are the box's [1/2 1/2] (centred) convolved with the
// bilinear tent: per axis the mean of two bilinear taps at +-1/2 low-resolution texel. Two
// single-tap passes instead of four taps per target pixel; weights 1/2 are exact in llvmpipe's
// 8-bit bilinear weights. Whole vec4: llvmpipe's sampling takes a slower path for swizzled .rgb.
uniform sampler2D u_image;   // the low-resolution lit image (alpha 1), bilinear, clamp to edge

out vec4 f_color;

void main() {
    f_color = texture(u_image, (gl_FragCoord.xy + 0.5) / vec2(textureSize(u_image, 0)));
}
