/*
 * main.h -- test stand-in for the main.h STM32CubeMX generates: declarations of the STM32Cube
 * HAL calls and macros smampc_app.c uses, with the HAL's names and signatures (STM32CubeF4),
 * so the example compiles with arm-none-eabi-gcc without the vendor's package. board_sim.c
 * implements them against a simulated wire. Not for a real project: there, CubeMX's main.h
 * brings the real HAL.
 */
#ifndef SMAMPC_TEST_MAIN_H
#define SMAMPC_TEST_MAIN_H
#include <stdint.h>

typedef enum { HAL_OK = 0x00U, HAL_ERROR = 0x01U, HAL_BUSY = 0x02U, HAL_TIMEOUT = 0x03U }
    HAL_StatusTypeDef;
typedef enum { RESET = 0U, SET = !RESET } FlagStatus;

typedef struct {
  volatile uint32_t CR1, CR2, SMCR, DIER, SR, EGR, CCMR1, CCMR2, CCER, CNT, PSC, ARR, RCR, CCR1,
      CCR2, CCR3, CCR4;
} TIM_TypeDef;
typedef struct {
  volatile uint32_t SR, CR1, CR2, DR;
} ADC_TypeDef;
typedef struct {
  TIM_TypeDef *Instance;
} TIM_HandleTypeDef;
typedef struct {
  ADC_TypeDef *Instance;
} ADC_HandleTypeDef;

#define TIM_CHANNEL_1 0x00000000U
#define TIM_CHANNEL_2 0x00000004U
#define TIM_CHANNEL_3 0x00000008U
#define TIM_CHANNEL_4 0x0000000CU
#define TIM_FLAG_UPDATE 0x00000001U /* TIM_SR_UIF */

#define __HAL_TIM_GET_AUTORELOAD(__HANDLE__) ((__HANDLE__)->Instance->ARR)
#define __HAL_TIM_GET_FLAG(__HANDLE__, __FLAG__) \
  (((__HANDLE__)->Instance->SR & (__FLAG__)) == (__FLAG__))
#define __HAL_TIM_SET_COMPARE(__HANDLE__, __CHANNEL__, __COMPARE__)                   \
  (((__CHANNEL__) == TIM_CHANNEL_1)   ? ((__HANDLE__)->Instance->CCR1 = (__COMPARE__)) \
   : ((__CHANNEL__) == TIM_CHANNEL_2) ? ((__HANDLE__)->Instance->CCR2 = (__COMPARE__)) \
   : ((__CHANNEL__) == TIM_CHANNEL_3) ? ((__HANDLE__)->Instance->CCR3 = (__COMPARE__)) \
                                      : ((__HANDLE__)->Instance->CCR4 = (__COMPARE__)))

HAL_StatusTypeDef HAL_ADC_Start(ADC_HandleTypeDef *hadc);
HAL_StatusTypeDef HAL_ADC_PollForConversion(ADC_HandleTypeDef *hadc, uint32_t Timeout);
uint32_t HAL_ADC_GetValue(ADC_HandleTypeDef *hadc);
HAL_StatusTypeDef HAL_TIM_PWM_Start(TIM_HandleTypeDef *htim, uint32_t Channel);
HAL_StatusTypeDef HAL_TIM_Base_Start_IT(TIM_HandleTypeDef *htim);
void HAL_TIM_PeriodElapsedCallback(TIM_HandleTypeDef *htim);

#endif
