/*
 * board_sim.c -- the HAL calls of main.h against a simulated board, and a main() that plays
 * HAL_TIM_IRQHandler: for each of SIM_TICKS timer periods it clears the update flag and calls
 * HAL_TIM_PeriodElapsedCallback, as the HAL does. The wire is first order in the PWM duty,
 * y(t+1) = 0.95 y(t) + 0.4 duty(t) mm (DC gain 8 mm at full duty); the ADC returns
 * y * 4095 / 10 mm counts (12 bit), and a failed conversion at tick SIM_BAD_TICK. Output, one
 * line per tick: tick, position mm, PWM compare, samples, overruns, last current A.
 */
#include <stdio.h>

#include "main.h"
#include "smampc_app.h"

#ifndef SIM_TICKS
#define SIM_TICKS 200
#endif
#ifndef SIM_BAD_TICK
#define SIM_BAD_TICK 50
#endif

static TIM_TypeDef tim6_regs, tim3_regs;
static ADC_TypeDef adc1_regs;
TIM_HandleTypeDef htim6 = {&tim6_regs}, htim3 = {&tim3_regs};
ADC_HandleTypeDef hadc1 = {&adc1_regs};
static double position_mm;
static long tick;
static int pwm_started, tick_started;

HAL_StatusTypeDef HAL_ADC_Start(ADC_HandleTypeDef *hadc) {
  double counts = position_mm * 4095.0 / 10.0;
  if (counts < 0.0) counts = 0.0;
  if (counts > 4095.0) counts = 4095.0;
  hadc->Instance->DR = (uint32_t)(counts + 0.5);
  return HAL_OK;
}
HAL_StatusTypeDef HAL_ADC_PollForConversion(ADC_HandleTypeDef *hadc, uint32_t Timeout) {
  (void)hadc;
  (void)Timeout;
  return tick == SIM_BAD_TICK ? HAL_TIMEOUT : HAL_OK;
}
uint32_t HAL_ADC_GetValue(ADC_HandleTypeDef *hadc) { return hadc->Instance->DR; }
HAL_StatusTypeDef HAL_TIM_PWM_Start(TIM_HandleTypeDef *htim, uint32_t Channel) {
  pwm_started = htim == &htim3 && Channel == TIM_CHANNEL_1;
  return pwm_started ? HAL_OK : HAL_ERROR;
}
HAL_StatusTypeDef HAL_TIM_Base_Start_IT(TIM_HandleTypeDef *htim) {
  tick_started = htim == &htim6;
  return tick_started ? HAL_OK : HAL_ERROR;
}

int main(void) {
  tim3_regs.ARR = 999u; /* PWM period: 1000 counts */
  smampc_app_set_reference(3.0);
  if (smampc_app_init() != 0 || !pwm_started || !tick_started) {
    printf("# init failed\n");
    return 1;
  }
  for (tick = 0; tick < SIM_TICKS; ++tick) {
    double duty;
    tim6_regs.SR &= ~TIM_FLAG_UPDATE; /* HAL_TIM_IRQHandler clears the flag, then calls back */
    HAL_TIM_PeriodElapsedCallback(&htim6);
    HAL_TIM_PeriodElapsedCallback(&htim3); /* another timer's interrupt: ignored */
    duty = (double)tim3_regs.CCR1 / (double)(tim3_regs.ARR + 1u);
    printf("%ld,%.9g,%lu,%lu,%lu,%.9g\n", tick, position_mm, (unsigned long)tim3_regs.CCR1,
           smampc_app_samples(), smampc_app_poll(), smampc_app_last_current());
    position_mm = 0.95 * position_mm + 0.4 * duty;
  }
  printf("# done\n");
  return 0;
}
