package iwip;

import java.io.File;
import java.util.ArrayList;
import java.util.List;
import java.util.Locale;

import no.ntnu.ihb.fmi4j.importer.fmi2.CoSimulationFmu;
import no.ntnu.ihb.fmi4j.importer.fmi2.CoSimulationSlave;
import no.ntnu.ihb.fmi4j.importer.fmi2.Fmu;
import no.ntnu.ihb.fmi4j.modeldescription.variables.ModelVariables;

/**
 * Simulates an FMI 2.0 co-simulation FMU with FMI4j at a fixed communication step.
 *
 * <pre>
 * Fmi4jSim FMU STEP N OUT1,OUT2,... [NAME=VALUE ...]
 * </pre>
 *
 * Each NAME=VALUE sets a real variable (parameter, start value or input) before
 * initialisation; inputs keep that value for the whole run.  Prints one CSV
 * line per communication step, after its doStep: the time, then the outputs,
 * each as the shortest decimal that parses back to the same double.
 */
public final class Fmi4jSim {

    public static void main(String[] args) throws Exception {
        if (args.length < 4) {
            System.err.println("usage: Fmi4jSim FMU STEP N OUT1,OUT2,... [NAME=VALUE ...]");
            System.exit(2);
        }
        File fmuFile = new File(args[0]);
        double step = Double.parseDouble(args[1]);
        int n = Integer.parseInt(args[2]);
        String[] outNames = args[3].split(",");

        try (Fmu fmu = Fmu.from(fmuFile)) {
            CoSimulationFmu cs = fmu.asCoSimulationFmu();
            CoSimulationSlave slave = cs.newInstance("fmi4j");
            ModelVariables vars = slave.getModelVariables();

            List<Long> setRefs = new ArrayList<>();
            List<Double> setValues = new ArrayList<>();
            for (int i = 4; i < args.length; i++) {
                int eq = args[i].indexOf('=');
                if (eq < 1) {
                    throw new IllegalArgumentException("expected NAME=VALUE, got " + args[i]);
                }
                setRefs.add(vars.getValueReference(args[i].substring(0, eq)));
                setValues.add(Double.parseDouble(args[i].substring(eq + 1)));
            }
            long[] outRefs = vars.getValueReferences(outNames);

            check(slave.setupExperiment(0.0, 0.0, 0.0), slave, "setupExperiment");
            if (!setRefs.isEmpty()) {
                long[] refs = setRefs.stream().mapToLong(Long::longValue).toArray();
                double[] values = setValues.stream().mapToDouble(Double::doubleValue).toArray();
                checkStatus(slave.writeReal(refs, values).isOK(), slave, "writeReal");
            }
            check(slave.enterInitializationMode(), slave, "enterInitializationMode");
            check(slave.exitInitializationMode(), slave, "exitInitializationMode");

            StringBuilder out = new StringBuilder();
            double[] values = new double[outRefs.length];
            for (int i = 0; i < n; i++) {
                double t = i * step;
                check(slave.doStep(t, step), slave, "doStep at t=" + t);
                t = (i + 1) * step;
                checkStatus(slave.readReal(outRefs, values).isOK(), slave, "readReal");
                out.append(repr(t));
                for (double v : values) {
                    out.append(',').append(repr(v));
                }
                out.append('\n');
            }
            check(slave.terminate(), slave, "terminate");
            slave.close();
            System.out.print(out);
        }
    }

    /** Shortest decimal that parses back to the same double. */
    private static String repr(double v) {
        return Double.toString(v).toLowerCase(Locale.ROOT);
    }

    private static void check(boolean ok, CoSimulationSlave slave, String what) {
        checkStatus(ok, slave, what);
    }

    private static void checkStatus(boolean ok, CoSimulationSlave slave, String what) {
        if (!ok) {
            System.err.println("FMI4j: " + what + " failed, status " + slave.getLastStatus());
            System.exit(1);
        }
    }
}
