/*
 * smampc_app.c -- the generated controller in an STM32Cube (HAL) project.
 *
 * One sample per interrupt of a timer running at the controller's period (p[dt], by default
 * SMAMPC_P_DT_DEFAULT s): read the position sensor (ADC), step the controller, write the
 * current (PWM duty). The three places a board needs filling in are marked "USER:":
 *   1. app_read_position_mm()  -- ADC counts to mm (the sensor's calibration);
 *   2. app_write_current_a()   -- amperes to a PWM compare value (the driver's gain);
 *   3. the handles and channels below (the peripherals chosen in CubeMX).
 * Everything else is the library's: add lib/ to the project (all its .c files may be compiled)
 * and this folder, and never compile with -ffast-math (smampc.h stops such a build).
 *
 * main.h is the one CubeMX generates: it brings stm32xxxx_hal.h and the handles (hadc1, htim6,
 * htim3, ...). No heap; the controller's state is one static object.
 */
#include "main.h"

#include <math.h>

#include "smampc.h"
#include "smampc_app.h"

/* ---- USER: the peripherals (names as CubeMX writes them into main.c) ---------------------- */
#ifndef SMAMPC_APP_ADC
#define SMAMPC_APP_ADC hadc1 /* the position sensor's ADC, single conversion, software start */
#endif
#ifndef SMAMPC_APP_TICK_TIM
#define SMAMPC_APP_TICK_TIM htim6 /* basic timer, update interrupt every p[dt] seconds */
#endif
#ifndef SMAMPC_APP_PWM_TIM
#define SMAMPC_APP_PWM_TIM htim3 /* PWM timer driving the wire's MOSFET */
#endif
#ifndef SMAMPC_APP_PWM_CHANNEL
#define SMAMPC_APP_PWM_CHANNEL TIM_CHANNEL_1
#endif
/* the sensor: position = SMAMPC_APP_MM_PER_COUNT * counts + SMAMPC_APP_MM_OFFSET (12-bit ADC,
 * a 10 mm potentiometer over the full range, as an example) */
#ifndef SMAMPC_APP_MM_PER_COUNT
#define SMAMPC_APP_MM_PER_COUNT (10.0 / 4095.0)
#endif
#ifndef SMAMPC_APP_MM_OFFSET
#define SMAMPC_APP_MM_OFFSET 0.0
#endif
/* the driver: the current at 100 % duty, A (a linear current driver, as an example) */
#ifndef SMAMPC_APP_AMPS_FULL_DUTY
#define SMAMPC_APP_AMPS_FULL_DUTY 1.0
#endif

extern ADC_HandleTypeDef SMAMPC_APP_ADC;
extern TIM_HandleTypeDef SMAMPC_APP_TICK_TIM;
extern TIM_HandleTypeDef SMAMPC_APP_PWM_TIM;

static smampc_state controller; /* all of the controller's RAM: sizeof(smampc_state) bytes */
static smampc_real reference[SMAMPC_NW > 0 ? SMAMPC_NW : 1];
static volatile double setpoint_mm = 0.0;
static volatile unsigned long samples, overruns;
static volatile double last_current;
static volatile int running;

/* ---- USER 1: the ADC read --------------------------------------------------------------- */
static smampc_real app_read_position_mm(void) {
  uint32_t counts;
  if (HAL_ADC_Start(&SMAMPC_APP_ADC) != HAL_OK) return (smampc_real)NAN;
  if (HAL_ADC_PollForConversion(&SMAMPC_APP_ADC, 1) != HAL_OK) return (smampc_real)NAN;
  counts = HAL_ADC_GetValue(&SMAMPC_APP_ADC);
  /* NaN (a failed conversion) is rejected by the controller, as are rails and spikes */
  return (smampc_real)(SMAMPC_APP_MM_PER_COUNT * (double)counts + SMAMPC_APP_MM_OFFSET);
}

/* ---- USER 2: the PWM write -------------------------------------------------------------- */
static void app_write_current_a(double current_a) {
  /* current_a is always finite and within [u_min, u_max] (0 on any internal failure) */
  uint32_t period = __HAL_TIM_GET_AUTORELOAD(&SMAMPC_APP_PWM_TIM) + 1u;
  double duty = current_a / SMAMPC_APP_AMPS_FULL_DUTY;
  if (!(duty > 0.0)) duty = 0.0;
  if (duty > 1.0) duty = 1.0;
  __HAL_TIM_SET_COMPARE(&SMAMPC_APP_PWM_TIM, SMAMPC_APP_PWM_CHANNEL,
                        (uint32_t)(duty * (double)period + 0.5));
  last_current = current_a;
}

/* ---- the reference preview: w[k] = r(t + k dt), here a constant setpoint ---------------- */
static void app_reference_preview(smampc_real *w, int nw) {
  int k;
  for (k = 0; k < nw; ++k) w[k] = (smampc_real)setpoint_mm;
}

int smampc_app_init(void) {
  running = 0;
  samples = overruns = 0;
  if (smampc_init(&controller, NULL) != SMAMPC_OK) return 1; /* the manifest's p0 and x0 */
  /* run-time parameters by name, e.g. a lower current limit (A):
   *   smampc_real p[SMAMPC_NP]; ... p[SMAMPC_P_U_MAX_OFFSET] = 0.8; smampc_set_p(&controller, p); */
  app_write_current_a(0.0);
  if (HAL_TIM_PWM_Start(&SMAMPC_APP_PWM_TIM, SMAMPC_APP_PWM_CHANNEL) != HAL_OK) return 2;
  running = 1;
  if (HAL_TIM_Base_Start_IT(&SMAMPC_APP_TICK_TIM) != HAL_OK) {
    running = 0;
    return 3;
  }
  return 0;
}

void smampc_app_on_timer(void *htim) {
  smampc_real y;
  if ((TIM_HandleTypeDef *)htim != &SMAMPC_APP_TICK_TIM || !running) return;
  y = app_read_position_mm();
  app_reference_preview(reference, SMAMPC_NW);
  app_write_current_a((double)smampc_step_native(&controller, y, reference));
  ++samples;
  /* the HAL clears the update flag before this callback: set again, the next period has
   * already elapsed during this sample (an overrun: that interrupt is taken late) */
  if (__HAL_TIM_GET_FLAG(&SMAMPC_APP_TICK_TIM, TIM_FLAG_UPDATE) != RESET) ++overruns;
}

#ifndef SMAMPC_APP_NO_TIM_CALLBACK
/* Overrides the HAL's weak callback. If CubeMX already defines it in main.c (a TIM as the HAL
 * time base), compile with -DSMAMPC_APP_NO_TIM_CALLBACK and call smampc_app_on_timer(htim)
 * from there. */
void HAL_TIM_PeriodElapsedCallback(TIM_HandleTypeDef *htim) { smampc_app_on_timer(htim); }
#endif

unsigned long smampc_app_poll(void) { return overruns; }

void smampc_app_set_reference(double position_mm) { setpoint_mm = position_mm; }

unsigned long smampc_app_samples(void) { return samples; }

double smampc_app_last_current(void) { return last_current; }
