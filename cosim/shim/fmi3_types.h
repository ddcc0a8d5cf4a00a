/*
 * fmi3_types.h - the FMI 3.0 C API types (FMI 3.0 standard, section 2.2: fmi3PlatformTypes.h,
 * fmi3FunctionTypes.h), declared here for the FMI 3.0 front (fmi3_shim.c) and the bridge to
 * the Python slave (fmi3_bridge.c). Only the types and the function list; the functions are
 * defined in those two files.
 *
 * FMI3_FUNCTIONS(X) lists every function of the FMI 3.0 API that takes an instance, as
 * X(name, parameter list, argument list): the front forwards each of them to the bridge,
 * the bridge defines each of them (the unsupported ones return fmi3Error with a log message).
 */
#ifndef COSIM_FMI3_TYPES_H
#define COSIM_FMI3_TYPES_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

typedef void* fmi3Instance;
typedef void* fmi3InstanceEnvironment;
typedef void* fmi3FMUState;
typedef uint32_t fmi3ValueReference;
typedef float fmi3Float32;
typedef double fmi3Float64;
typedef int8_t fmi3Int8;
typedef uint8_t fmi3UInt8;
typedef int16_t fmi3Int16;
typedef uint16_t fmi3UInt16;
typedef int32_t fmi3Int32;
typedef uint32_t fmi3UInt32;
typedef int64_t fmi3Int64;
typedef uint64_t fmi3UInt64;
typedef bool fmi3Boolean;
typedef char fmi3Char;
typedef const fmi3Char* fmi3String;
typedef uint8_t fmi3Byte;
typedef const fmi3Byte* fmi3Binary;
typedef bool fmi3Clock;

typedef enum { fmi3OK, fmi3Warning, fmi3Discard, fmi3Error, fmi3Fatal } fmi3Status;
typedef enum { fmi3Independent, fmi3Constant, fmi3Fixed, fmi3Tunable, fmi3Discrete, fmi3Dependent } fmi3DependencyKind;
typedef enum { fmi3IntervalNotYetKnown, fmi3IntervalUnchanged, fmi3IntervalChanged } fmi3IntervalQualifier;

typedef void (*fmi3LogMessageCallback)(fmi3InstanceEnvironment instanceEnvironment, fmi3Status status,
                                       fmi3String category, fmi3String message);
typedef void (*fmi3ClockUpdateCallback)(fmi3InstanceEnvironment instanceEnvironment);
typedef void (*fmi3IntermediateUpdateCallback)(fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3Float64 intermediateUpdateTime,
                                               fmi3Boolean intermediateVariableSetRequested,
                                               fmi3Boolean intermediateVariableGetAllowed,
                                               fmi3Boolean intermediateStepFinished, fmi3Boolean canReturnEarly,
                                               fmi3Boolean* earlyReturnRequested, fmi3Float64* earlyReturnTime);
typedef void (*fmi3LockPreemptionCallback)(void);
typedef void (*fmi3UnlockPreemptionCallback)(void);

#define FMI3_INSTANTIATE_CS_PARAMS \
    (fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath, fmi3Boolean visible, \
     fmi3Boolean loggingOn, fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed, \
     const fmi3ValueReference requiredIntermediateVariables[], size_t nRequiredIntermediateVariables, \
     fmi3InstanceEnvironment instanceEnvironment, fmi3LogMessageCallback logMessage, \
     fmi3IntermediateUpdateCallback intermediateUpdate)
#define FMI3_INSTANTIATE_CS_ARGS \
    (instanceName, instantiationToken, resourcePath, visible, loggingOn, eventModeUsed, earlyReturnAllowed, \
     requiredIntermediateVariables, nRequiredIntermediateVariables, instanceEnvironment, logMessage, \
     intermediateUpdate)

/* the typed getters and setters: X(type name, C type) */
#define FMI3_VALUE_TYPES(X) \
    X(Float32, fmi3Float32) X(Float64, fmi3Float64) X(Int8, fmi3Int8) X(UInt8, fmi3UInt8) \
    X(Int16, fmi3Int16) X(UInt16, fmi3UInt16) X(Int32, fmi3Int32) X(UInt32, fmi3UInt32) \
    X(Int64, fmi3Int64) X(UInt64, fmi3UInt64) X(Boolean, fmi3Boolean) X(String, fmi3String)

#define FMI3_VR_PARAMS fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences

/* every fmi3Status function that takes an instance, except the typed getters and setters */
#define FMI3_FUNCTIONS(X) \
    X(fmi3SetDebugLogging, (fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories, const fmi3String categories[]), (instance, loggingOn, nCategories, categories)) \
    X(fmi3EnterInitializationMode, (fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance, fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime), (instance, toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime)) \
    X(fmi3ExitInitializationMode, (fmi3Instance instance), (instance)) \
    X(fmi3EnterEventMode, (fmi3Instance instance), (instance)) \
    X(fmi3Terminate, (fmi3Instance instance), (instance)) \
    X(fmi3Reset, (fmi3Instance instance), (instance)) \
    X(fmi3GetBinary, (FMI3_VR_PARAMS, size_t valueSizes[], fmi3Binary values[], size_t nValues), (instance, valueReferences, nValueReferences, valueSizes, values, nValues)) \
    X(fmi3SetBinary, (FMI3_VR_PARAMS, const size_t valueSizes[], const fmi3Binary values[], size_t nValues), (instance, valueReferences, nValueReferences, valueSizes, values, nValues)) \
    X(fmi3GetClock, (FMI3_VR_PARAMS, fmi3Clock values[]), (instance, valueReferences, nValueReferences, values)) \
    X(fmi3SetClock, (FMI3_VR_PARAMS, const fmi3Clock values[]), (instance, valueReferences, nValueReferences, values)) \
    X(fmi3GetNumberOfVariableDependencies, (fmi3Instance instance, fmi3ValueReference valueReference, size_t* nDependencies), (instance, valueReference, nDependencies)) \
    X(fmi3GetVariableDependencies, (fmi3Instance instance, fmi3ValueReference dependent, size_t elementIndicesOfDependent[], fmi3ValueReference independents[], size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[], size_t nDependencies), (instance, dependent, elementIndicesOfDependent, independents, elementIndicesOfIndependents, dependencyKinds, nDependencies)) \
    X(fmi3GetFMUState, (fmi3Instance instance, fmi3FMUState* FMUState), (instance, FMUState)) \
    X(fmi3SetFMUState, (fmi3Instance instance, fmi3FMUState FMUState), (instance, FMUState)) \
    X(fmi3FreeFMUState, (fmi3Instance instance, fmi3FMUState* FMUState), (instance, FMUState)) \
    X(fmi3SerializedFMUStateSize, (fmi3Instance instance, fmi3FMUState FMUState, size_t* size), (instance, FMUState, size)) \
    X(fmi3SerializeFMUState, (fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[], size_t size), (instance, FMUState, serializedState, size)) \
    X(fmi3DeserializeFMUState, (fmi3Instance instance, const fmi3Byte serializedState[], size_t size, fmi3FMUState* FMUState), (instance, serializedState, size, FMUState)) \
    X(fmi3GetDirectionalDerivative, (fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity), (instance, unknowns, nUnknowns, knowns, nKnowns, seed, nSeed, sensitivity, nSensitivity)) \
    X(fmi3GetAdjointDerivative, (fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity), (instance, unknowns, nUnknowns, knowns, nKnowns, seed, nSeed, sensitivity, nSensitivity)) \
    X(fmi3EnterConfigurationMode, (fmi3Instance instance), (instance)) \
    X(fmi3ExitConfigurationMode, (fmi3Instance instance), (instance)) \
    X(fmi3GetIntervalDecimal, (FMI3_VR_PARAMS, fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]), (instance, valueReferences, nValueReferences, intervals, qualifiers)) \
    X(fmi3GetIntervalFraction, (FMI3_VR_PARAMS, fmi3UInt64 counters[], fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[]), (instance, valueReferences, nValueReferences, counters, resolutions, qualifiers)) \
    X(fmi3GetShiftDecimal, (FMI3_VR_PARAMS, fmi3Float64 shifts[]), (instance, valueReferences, nValueReferences, shifts)) \
    X(fmi3GetShiftFraction, (FMI3_VR_PARAMS, fmi3UInt64 counters[], fmi3UInt64 resolutions[]), (instance, valueReferences, nValueReferences, counters, resolutions)) \
    X(fmi3SetIntervalDecimal, (FMI3_VR_PARAMS, const fmi3Float64 intervals[]), (instance, valueReferences, nValueReferences, intervals)) \
    X(fmi3SetIntervalFraction, (FMI3_VR_PARAMS, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]), (instance, valueReferences, nValueReferences, counters, resolutions)) \
    X(fmi3SetShiftDecimal, (FMI3_VR_PARAMS, const fmi3Float64 shifts[]), (instance, valueReferences, nValueReferences, shifts)) \
    X(fmi3SetShiftFraction, (FMI3_VR_PARAMS, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]), (instance, valueReferences, nValueReferences, counters, resolutions)) \
    X(fmi3EvaluateDiscreteStates, (fmi3Instance instance), (instance)) \
    X(fmi3UpdateDiscreteStates, (fmi3Instance instance, fmi3Boolean* discreteStatesNeedUpdate, fmi3Boolean* terminateSimulation, fmi3Boolean* nominalsOfContinuousStatesChanged, fmi3Boolean* valuesOfContinuousStatesChanged, fmi3Boolean* nextEventTimeDefined, fmi3Float64* nextEventTime), (instance, discreteStatesNeedUpdate, terminateSimulation, nominalsOfContinuousStatesChanged, valuesOfContinuousStatesChanged, nextEventTimeDefined, nextEventTime)) \
    X(fmi3EnterContinuousTimeMode, (fmi3Instance instance), (instance)) \
    X(fmi3CompletedIntegratorStep, (fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean* enterEventMode, fmi3Boolean* terminateSimulation), (instance, noSetFMUStatePriorToCurrentPoint, enterEventMode, terminateSimulation)) \
    X(fmi3SetTime, (fmi3Instance instance, fmi3Float64 time), (instance, time)) \
    X(fmi3SetContinuousStates, (fmi3Instance instance, const fmi3Float64 continuousStates[], size_t nContinuousStates), (instance, continuousStates, nContinuousStates)) \
    X(fmi3GetContinuousStateDerivatives, (fmi3Instance instance, fmi3Float64 derivatives[], size_t nContinuousStates), (instance, derivatives, nContinuousStates)) \
    X(fmi3GetEventIndicators, (fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators), (instance, eventIndicators, nEventIndicators)) \
    X(fmi3GetContinuousStates, (fmi3Instance instance, fmi3Float64 continuousStates[], size_t nContinuousStates), (instance, continuousStates, nContinuousStates)) \
    X(fmi3GetNominalsOfContinuousStates, (fmi3Instance instance, fmi3Float64 nominals[], size_t nContinuousStates), (instance, nominals, nContinuousStates)) \
    X(fmi3GetNumberOfEventIndicators, (fmi3Instance instance, size_t* nEventIndicators), (instance, nEventIndicators)) \
    X(fmi3GetNumberOfContinuousStates, (fmi3Instance instance, size_t* nContinuousStates), (instance, nContinuousStates)) \
    X(fmi3EnterStepMode, (fmi3Instance instance), (instance)) \
    X(fmi3GetOutputDerivatives, (FMI3_VR_PARAMS, const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues), (instance, valueReferences, nValueReferences, orders, values, nValues)) \
    X(fmi3DoStep, (fmi3Instance instance, fmi3Float64 currentCommunicationPoint, fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean* eventHandlingNeeded, fmi3Boolean* terminateSimulation, fmi3Boolean* earlyReturn, fmi3Float64* lastSuccessfulTime), (instance, currentCommunicationPoint, communicationStepSize, noSetFMUStatePriorToCurrentPoint, eventHandlingNeeded, terminateSimulation, earlyReturn, lastSuccessfulTime)) \
    X(fmi3ActivateModelPartition, (fmi3Instance instance, fmi3ValueReference clockReference, fmi3Float64 activationTime), (instance, clockReference, activationTime))

/* the bridge's own entry points, looked up by the front (the FMI names prefixed) */
#define BRIDGE_PREFIX "cosim_bridge_"

#endif /* COSIM_FMI3_TYPES_H */
