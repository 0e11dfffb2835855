/* A diagnosis aid for benchmarks/kernels.py (see its docstring), not part of a run.

   LD_PRELOADed, it gives MuJoCo a sin, cos and sincos whose bits do not depend on which variant
   of glibc's libm the CPU selects: the arithmetic of controllers.portable.sin_cos, the same
   operations in the same order (so the same bits), compiled without FMA contraction:

       gcc -O2 -ffp-contract=off -fno-builtin -shared -fPIC -o libdetsincos.so \
           tools/det_sincos.c -lm

   x = y + n pi/2 with n = rint(2x/pi); pi/2 split into three parts of 30 significant bits
   (exact products with n while |n| < 2^23) and a rounded rest; the reduced y as a double-double;
   Taylor polynomials of sin and cos (coefficients 1/k! rounded once) on |y| <= pi/4. */
#include <math.h>

static const double PIO2[4] = {0x1.921fb54p+0, 0x1.10b46118p-30, 0x1.313198ap-61,
                               0x1.701b839a25205p-92};
static const double TWO_OVER_PI = 0x1.45f306dc9c883p-1;
static const double SPLIT = 134217729.0; /* 2^27 + 1 */
static double SIN[8], COS[8];           /* -1/3!, 1/5!, ..., 1/17! and 1/4!, -1/6!, ..., 1/18! */

__attribute__((constructor)) static void coefficients(void) {
  double f = 1.0; /* k! is exact in a double for k <= 18 */
  for (int k = 1; k <= 18; k++) {
    f *= k;
    if (k >= 3 && k % 2 == 1) SIN[(k - 3) / 2] = ((k - 3) / 2 % 2 ? 1.0 : -1.0) / f;
    if (k >= 4 && k % 2 == 0) COS[(k - 4) / 2] = ((k - 4) / 2 % 2 ? -1.0 : 1.0) / f;
  }
}

static double horner(const double *c, int count, double z) {
  double acc = c[count - 1];
  for (int i = count - 2; i >= 0; i--) acc = c[i] + z * acc;
  return acc;
}

static void two_sum(double a, double b, double *s, double *e) {
  *s = a + b;
  double bb = *s - a;
  *e = (a - (*s - bb)) + (b - bb);
}

static void split(double a, double *hi, double *lo) {
  double c = SPLIT * a;
  *hi = c - (c - a);
  *lo = a - *hi;
}

static double two_prod_err(double a, double b, double p) {
  double ah, al, bh, bl;
  split(a, &ah, &al);
  split(b, &bh, &bl);
  return ((ah * bh - p) + ah * bl + al * bh) + al * bl;
}

static void det_sincos(double x, double *sp, double *cp) {
  if (!isfinite(x)) { *sp = *cp = NAN; return; }
  if (x == 0.0) { *sp = x; *cp = 1.0; return; }
  double n = rint(x * TWO_OVER_PI);
  double r = x - n * PIO2[0], s, e1, e2;
  two_sum(r, -(n * PIO2[1]), &s, &e1);
  two_sum(s, -(n * PIO2[2]), &s, &e2);
  double tail = (e1 + e2) - n * PIO2[3];
  double y0 = s + tail, y1 = (s - y0) + tail;
  double zh = y0 * y0, zl = two_prod_err(y0, y0, zh);
  double ks = y0 + (y0 * zh * horner(SIN, 8, zh) + y1 * (1.0 - 0.5 * zh));
  double hz = 0.5 * zh, w = 1.0 - hz, w_err = (1.0 - w) - hz;
  double kc = w + ((w_err - 0.5 * zl) + (zh * zh * horner(COS, 8, zh) - y0 * y1));
  double table[4] = {ks, kc, -ks, -kc};
  int q = (int)((long long)n & 3);
  *sp = table[q];
  *cp = table[(q + 1) & 3];
}

/* the exported names call det_sincos: a sin written as sincos would be folded back into a
   call of sin by the compiler's knowledge of these functions (-fno-builtin avoids it too) */
void sincos(double x, double *sp, double *cp) { det_sincos(x, sp, cp); }
double sin(double x) { double s, c; det_sincos(x, &s, &c); return s; }
double cos(double x) { double s, c; det_sincos(x, &s, &c); return c; }
